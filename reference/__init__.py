"""shadecmp's references: exact and physical ground truth with Mitsuba 3 (DESIGN.md section 4).

Not built yet (issue 3). Imports flow ``localmodel`` ← ``reference`` ← ``compare``.
"""
