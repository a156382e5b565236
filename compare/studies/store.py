"""A study's result store: finished tasks as files, reused when the study runs again."""

from __future__ import annotations

import json
import os
import time

import reference
from localmodel._files import atomic_write, claim_folder, clean_stale, content_key, plain, to_json
from reference import Reference

from .plan import FORMAT, Task

__all__ = ["ResultStore"]

class ResultStore:
    """Finished tasks as files in one folder: ``<key>.json`` (the spec that was hashed and
    the result) and, for references, ``<key>.entry`` (a :mod:`reference.cache` entry,
    checksummed). Both are written beside their name and renamed into place, the entry
    first, so a ``.json`` means the task is whole. A file whose key, spec hash or checksums
    do not match is ignored (and its task run again)."""

    def __init__(self, folder: str):
        self.folder = folder
        claim_folder(folder, "study tasks")
        clean_stale(folder)       # temporary files of killed runs

    def _json(self, key: str) -> str:
        return os.path.join(self.folder, f"{key}.json")

    def load(self, task: Task) -> dict | None:
        """The stored record of ``task`` (``result`` or, for a reference, ``meta``), or None."""
        path = self._json(task.key)
        try:
            with open(path, "rb") as f:
                rec = json.loads(f.read().decode("utf-8"))
        except FileNotFoundError:
            return None
        except (OSError, ValueError):
            return None
        if not isinstance(rec, dict) or rec.get("key") != task.key or rec.get("format") != FORMAT:
            return None
        if content_key(rec.get("spec")) != task.key or content_key(rec["spec"]) != content_key(task.spec):
            return None
        if task.kind == "reference" and not os.path.exists(reference.cache.entry_path(task.key, self.folder)):
            return None
        return rec

    def load_reference(self, task: Task) -> dict | None:
        """A stored reference as a task result ``{"reference": Reference, ...}``, or None.
        Its arrays are read and checked now: one that does not match means the task runs
        again."""
        rec = self.load(task)
        entry = reference.cache.load(task.key, self.folder) if rec is not None else None
        if entry is None:
            return None
        try:
            ref = Reference.from_entry(entry.read_all(), entry.meta)
        except reference.cache.CorruptEntry:
            return None
        return {"kind": "reference", "key": task.key, "reference": ref, "versions": rec["versions"],
                "run": rec["run"]}

    def save(self, task: Task, result: dict, attempts: int) -> dict:
        """Store a finished task; returns its record."""
        rec = {"format": FORMAT, "key": task.key, "kind": task.kind, "spec": task.spec,
               "versions": result["versions"], "run": {**result["run"], "attempts": attempts,
                                                       "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}}
        if task.kind == "reference":
            ref = result["reference"]
            if reference.cache.store(task.key, *ref.to_entry(), self.folder, capped=False) is None:
                raise OSError(f"cannot store the reference in {self.folder}")
            rec["result"] = plain({**ref.meta(), "cached": ref.cached})
            rec["result"].pop("mapping", None)
            rec["mapping"] = plain(ref.meta()["mapping"])
        else:
            rec["result"] = result["result"]
        atomic_write(self._json(task.key), to_json(rec), durable=True)
        return json.loads(to_json(rec))


