"""What a run store says about its run: one typed record, encoded and decoded here only.

The store's `meta` table holds one row per field of `RunMeta` (key, JSON value). Reading is
tolerant, so that a store of another version still opens: an unknown key is ignored, a missing
one takes its default, and so do the settings' and the plan's fields. A value of the wrong type
is damage, and says which key it is.
"""
from __future__ import annotations

import dataclasses
import json
import types
import typing
from dataclasses import dataclass, field
from typing import Any, TypeVar

from cosim_opt.errors import CosimOptError
from cosim_opt.optimisers.settings import Settings

KINDS = ("run", "sensitivity", "doe")
STATES = ("running", "interrupted", "finished")


@dataclass(frozen=True)
class Plan:
    """What an analysis samples: kind ("sensitivity" or "doe"), method, size, seed."""

    kind: str
    method: str
    samples: int
    seed: int


@dataclass(frozen=True)
class RunMeta:
    """A campaign's record: what it ran on (the resolved study, the FMU's, a system's components'
    and the road file's hashes), how (the optimiser's settings or the analysis' plan), and how far it got."""

    kind: str = "run"  # one of KINDS
    study: dict[str, Any] | None = None  # the resolved study (Study.to_dict()); None: killed while starting
    fmu: str | None = None
    fmu_sha256: str | None = None
    road_sha256: str | None = None
    components_sha256: dict[str, str] | None = None  # a system's: each component's FMU (None: one FMU, or older)
    fmu_guid: str | None = None
    versions: dict[str, Any] = field(default_factory=dict)
    seed: int | None = None
    settings: Settings | None = None  # an optimisation's
    plan: Plan | None = None  # an analysis'
    state: str = "interrupted"  # as last written; rundir.state_of() tells a dead "running" apart
    started: str | None = None
    finished: str | None = None
    converged: bool = False
    heartbeat: float | None = None
    hv_scale: list[float] | None = None  # the hypervolume's fixed normalisation, once set
    # the first generation (a proposal's number, for the asynchronous surrogate) whose survival
    # ordered tied designs stably, the same on every CPU (optimisers.ties): 1 for a run since;
    # None for a store from before, made by pymoo's own order, until its first resume records
    # the generation it went on from
    stable_ties_from: int | None = None
    loop: dict[str, Any] | None = None  # the co-simulation loop of the last session (fmi.loop_info.loop_info_for)
    # the run's result as it finished (campaigns.optimisation.run_result): the digest of the
    # store's evaluations then (RunStore.evaluations_mark), the population size, and the
    # members' design vectors in order
    result: dict[str, Any] | None = None


_Record = TypeVar("_Record")


def decode(cls: type[_Record], data: object, where: str) -> _Record:
    """cls from a dict as stored: unknown keys ignored, missing ones their defaults, a wrong
    type a CosimOptError naming `where` and the key."""
    if not isinstance(data, dict):
        raise CosimOptError(f"{where} is damaged: expected a table, found {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if f.name not in data:
            continue
        value = data[f.name]
        expected = hints[f.name]
        if expected is Settings or expected == Settings | None:
            value = None if value is None else decode(Settings, value, f"{where} {f.name}")
        elif expected is Plan or expected == Plan | None:
            value = None if value is None else decode(Plan, value, f"{where} {f.name}")
        elif not _fits(value, expected):
            raise CosimOptError(f"{where} is damaged: {f.name} = {json.dumps(value)[:80]} is not "
                                f"{_type_name(expected)}")
        values[f.name] = value
    missing = [f.name for f in dataclasses.fields(cls)  # type: ignore[arg-type]
               if f.name not in values and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        raise CosimOptError(f"{where} is damaged: it lacks {', '.join(missing)}")
    return cls(**values)


def _fits(value: object, expected: Any) -> bool:
    options = typing.get_args(expected) if typing.get_origin(expected) in (typing.Union, types.UnionType) else (expected,)
    for option in options:
        base = typing.get_origin(option) or option
        if option is type(None) and value is None:
            return True
        if base is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            return True
        if base is int and isinstance(value, int) and not isinstance(value, bool):
            return True
        if base in (str, bool, dict, list) and isinstance(value, base):
            return True
    return False




def _type_name(expected: Any) -> str:
    return str(expected).replace("typing.", "").replace("NoneType", "None")


def encode(values: dict[str, Any]) -> list[tuple[str, str]]:
    """(key, JSON) rows of RunMeta fields; a name that is no field is a programming error."""
    names = {f.name for f in dataclasses.fields(RunMeta)}
    unknown = set(values) - names
    if unknown:
        raise TypeError(f"RunMeta has no field {', '.join(sorted(unknown))}")
    return [(k, json.dumps(_plain(v))) for k, v in values.items()]


def _plain(value: Any) -> Any:
    return dataclasses.asdict(value) if dataclasses.is_dataclass(value) and not isinstance(value, type) else value


def decode_rows(rows: list[tuple[str, str]], where: str) -> RunMeta:
    """RunMeta from the meta table's (key, JSON) rows."""
    data: dict[str, Any] = {}
    for key, text in rows:
        try:
            data[key] = json.loads(text)
        except (TypeError, ValueError):
            raise CosimOptError(f"{where} is damaged: its meta value {key!r} is no JSON") from None
    meta = decode(RunMeta, data, where)
    if meta.kind not in KINDS:
        raise CosimOptError(f"{where} is damaged: kind {meta.kind!r} is none of {', '.join(KINDS)}")
    return meta
