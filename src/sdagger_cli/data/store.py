"""The dataset store: D_i = D_{i-1} + D' as append-only shards on disk.

On-disk format (a directory, inspectable with numpy and any JSON reader)::

    index.json          {"format": "sdagger-dataset-v1", "camera_names": [...],
                         "shards": [{"file", "tag", "samples", "class_counts"}, ...]}
    shard_00000.npz     np.savez_compressed arrays: images (N,59,255,3) uint8, speeds (N,H)
                        float32, actions (N,2) float32, classes (N,) int64, camera (N,) int8,
                        s (N,) float32, lateral (N,) float32
    shard_00001.npz     D' of the next aggregation round, ...

Appending writes one new shard and then rewrites only the small index, both atomically; the
shards already there are never touched.
"""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path

import numpy as np

from sdagger_cli.data.samples import CAMERA_NAMES, Samples
from sdagger_cli.errors import UserInputError
from sdagger_cli.io import atomic_write_json, atomic_write_npz, read_npz
from sdagger_cli.labels import CLASS_NAMES

FORMAT = "sdagger-dataset-v1"


def shard_name(k: int) -> str:
    """The file of the ``k``-th shard (from 0): the D' of aggregation round k + 1 in a run's
    data/, pi_k's own drive in its detector_data/ (runs.manifest names them by this)."""
    return f"shard_{k:05d}.npz"


class Dataset:
    """D_i held in memory and, when ``root`` is given, as append-only shards on disk."""

    def __init__(self, root: Path | None = None, rounds: int | None = None):
        """``rounds``: read only the first ``rounds`` shards of ``root`` (a resume's committed
        ones; :meth:`truncate` drops the rest unread)."""
        self.root = Path(root) if root is not None else None
        self._parts: list[Samples] = []
        self._tags: list[str] = []
        self._cache: Samples | None = None
        if self.root is not None and (self.root / "index.json").exists():
            self._load(rounds)

    def __len__(self) -> int:
        return sum(len(p) for p in self._parts)

    @property
    def rounds(self) -> list[str]:
        return list(self._tags)

    @property
    def samples(self) -> Samples:
        """All samples, D_0 first; concatenated once per append."""
        if self._cache is None:
            if not self._parts:
                raise ValueError("the dataset is empty")
            self._cache = Samples.concat(self._parts)
        return self._cache

    def append(self, samples: Samples, tag: str) -> None:
        """D_i = D_{i-1} + D': one new shard on disk (if rooted), then the index."""
        if self.root is not None:
            index = self._index()
            name = shard_name(len(index["shards"]))
            arrays = {f.name: getattr(samples, f.name) for f in fields(Samples)}
            atomic_write_npz(self.root / name, arrays)
            counts = np.bincount(samples.classes, minlength=len(CLASS_NAMES))
            index["shards"].append(
                {
                    "file": name,
                    "tag": tag,
                    "samples": len(samples),
                    "class_counts": dict(zip(CLASS_NAMES, counts.tolist(), strict=True)),
                }
            )
            atomic_write_json(self.root / "index.json", index)
        self._parts.append(samples)
        self._tags.append(tag)
        self._cache = None

    def truncate(self, rounds: int) -> None:
        """Keep the first ``rounds`` rounds: drop what an interrupted run appended after its
        last completed iteration (the index is rewritten atomically, then the orphan shards
        are deleted)."""
        if self.root is not None and (self.root / "index.json").exists():
            index = self._index()
            dropped = index["shards"][rounds:]
            if dropped:
                index["shards"] = index["shards"][:rounds]
                atomic_write_json(self.root / "index.json", index)
            for shard in dropped:
                (self.root / shard["file"]).unlink(missing_ok=True)
        del self._parts[rounds:]
        del self._tags[rounds:]
        self._cache = None

    def _index(self) -> dict:
        path = self.root / "index.json"
        if path.exists():
            return json.loads(path.read_text())
        return {"format": FORMAT, "camera_names": list(CAMERA_NAMES), "shards": []}

    def _load(self, rounds: int | None) -> None:
        """The index's shards (its first ``rounds``), each read as plain arrays (no pickles):
        a missing, damaged or incomplete one is one UserInputError line naming it."""
        index = self._index()
        if index.get("format") != FORMAT:
            raise UserInputError(f"{self.root}: not an sdagger dataset (index.json format)")
        for shard in index["shards"][:rounds]:
            path = self.root / shard["file"]
            if not path.exists():
                raise UserInputError(f"{self.root}: missing shard {shard['file']}")
            arrays = read_npz(path)
            absent = [f.name for f in fields(Samples) if f.name not in arrays]
            if absent:
                raise UserInputError(f"{path}: not a dataset shard (no {absent[0]!r} array)")
            self._parts.append(Samples(**{f.name: arrays[f.name] for f in fields(Samples)}))
            self._tags.append(shard["tag"])
