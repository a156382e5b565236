"""shadecmp's comparisons, reports and command line (DESIGN.md section 5)."""
