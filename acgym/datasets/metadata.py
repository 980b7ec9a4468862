"""What a dataset records about itself: :class:`DatasetMetadata` (plain JSON, no pickle)."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

#: Allowed values of :attr:`DatasetMetadata.kind`.
DATASET_KINDS = ("expert", "surrogate", "other")

#: Version of the ``acil`` metadata block written by this code.
METADATA_VERSION = 1


@dataclass(frozen=True)
class DatasetMetadata:
    """Metadata stored with every ACIL dataset (Minari's ``metadata.json`` ``"acil"`` block, or
    the plain HDF5 root attribute ``metadata``).

    Attributes:
        env_id: gymnasium id of the env that produced the data, e.g. ``"ACIL/Maze2d-v0"``.
        task: constrained task label (``"M+B"``, ``"H+M"``, ...), None for unconstrained expert
            data.
        kind: ``"expert"``, ``"surrogate"`` (DTWIL output) or ``"other"`` (foreign data).
        expert_return: mean episode return of the demonstrating expert, if known.
        command: the command line (or call) that generated the data.
        constraint: for surrogate data, the constraint as a JSON dict such as
            ``{"type": "box", "bound": 0.1}`` (required when ``kind == "surrogate"``).
        description: free text.
        extra: any further JSON-serialisable facts (controller gains, success rate, ...).

    Raises:
        ValueError: a field has the wrong type, or the whole is not JSON-serialisable.
    """

    env_id: str
    task: str | None = None
    kind: str = "expert"
    expert_return: float | None = None
    command: str | None = None
    constraint: Mapping[str, Any] | None = None
    description: str | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.env_id, str) or not self.env_id:
            raise ValueError(
                f"DatasetMetadata.env_id must be a non-empty string, got {self.env_id!r}"
            )
        for name in ("task", "command", "description"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, str):
                raise ValueError(f"DatasetMetadata.{name} must be a string or None, got {value!r}")
        if self.kind not in DATASET_KINDS:
            raise ValueError(
                f"DatasetMetadata.kind must be one of {DATASET_KINDS}, got {self.kind!r}"
            )
        if self.expert_return is not None:
            if isinstance(self.expert_return, bool) or not isinstance(
                self.expert_return, (int, float)
            ):
                raise ValueError(
                    f"DatasetMetadata.expert_return must be a number, got {self.expert_return!r}"
                )
            if not math.isfinite(self.expert_return):
                raise ValueError(
                    f"DatasetMetadata.expert_return must be finite, got {self.expert_return}"
                )
            object.__setattr__(self, "expert_return", float(self.expert_return))
        if self.constraint is not None:
            if not isinstance(self.constraint, Mapping) or not isinstance(
                self.constraint.get("type"), str
            ):
                raise ValueError(
                    "DatasetMetadata.constraint must be a dict with a string 'type', such as "
                    f"{{'type': 'box', 'bound': 0.1}}, got {self.constraint!r}"
                )
            object.__setattr__(self, "constraint", dict(self.constraint))
        if self.kind == "surrogate" and self.constraint is None:
            raise ValueError(
                "surrogate datasets must record their constraint (DatasetMetadata.constraint)"
            )
        if not isinstance(self.extra, Mapping):
            raise ValueError(f"DatasetMetadata.extra must be a dict, got {self.extra!r}")
        object.__setattr__(self, "extra", dict(self.extra))
        try:
            json.dumps(self.to_dict(), allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"DatasetMetadata must be JSON-serialisable: {exc}") from exc

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (what is written to disk, plus ``"version"``)."""
        out = asdict(self)
        out["version"] = METADATA_VERSION
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DatasetMetadata:
        """Inverse of :meth:`to_dict`; unknown keys are an error (``version`` is checked).

        Raises:
            ValueError: unknown keys, a newer version, or invalid fields.
        """
        data = dict(data)
        version = data.pop("version", METADATA_VERSION)
        if not isinstance(version, int) or version > METADATA_VERSION:
            raise ValueError(
                f"metadata version {version!r} is newer than this acgym reads ({METADATA_VERSION});"
                " upgrade acgym"
            )
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(
                f"unknown metadata keys {sorted(unknown)}; known keys: {sorted(known)}"
            )
        if "env_id" not in data:
            raise ValueError("metadata lacks the required key 'env_id'")
        return cls(**data)

    @classmethod
    def coerce(cls, metadata: DatasetMetadata | Mapping[str, Any]) -> DatasetMetadata:
        """A ``DatasetMetadata`` from itself or from a dict of its fields."""
        if isinstance(metadata, cls):
            return metadata
        if isinstance(metadata, Mapping):
            return cls.from_dict(metadata)
        raise TypeError(
            f"metadata must be a DatasetMetadata or a dict, got {type(metadata).__name__}"
        )
