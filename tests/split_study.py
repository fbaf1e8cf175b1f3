"""The paper's study (examples/paper.toml) for the monolithic halfcar.fmu and, renamed to the
components' variables, for the split half car halfcar_split.ssp: the same road, designs and
objectives, so that their J values compare one to one."""
from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

from cosim_opt.problem.study import Study
from cosim_opt.problem.study_file import study_from_dict

PAPER = Path(__file__).resolve().parents[1] / "examples" / "paper.toml"
# monolithic name -> the split system's
SPLIT_NAMES = {"kf1": "front.k_spring", "kr1": "rear.k_spring", "bf": "front.damping", "br": "rear.damping",
               "kf2": "front.k_tyre", "kr2": "rear.k_tyre", "acc_front": "body.acc_front",
               "acc_rear": "body.acc_rear", "defl_front": "front.deflection", "defl_rear": "rear.deflection"}


def _paper(step_s: float, output_interval_s: float) -> dict[str, Any]:
    data = copy.deepcopy(tomllib.loads(PAPER.read_text()))
    data["simulation"].update(step_s=step_s, output_interval_s=output_interval_s)
    return data


def monolithic_study(step_s: float = 0.01, output_interval_s: float = 0.01) -> Study:
    """examples/paper.toml at this step, for halfcar.fmu."""
    return study_from_dict(_paper(step_s, output_interval_s))


def split_study(step_s: float = 0.01, output_interval_s: float = 0.01) -> Study:
    """examples/paper.toml at this step, addressed to halfcar_split.ssp's components: the road
    feeds front.z_road and rear.z_road (as values with their slope and curvature as input
    derivatives, where the monolithic FMU takes them as inputs of their own)."""
    data = _paper(step_s, output_interval_s)
    for item in data["design_variables"]:
        item["parameter"] = SPLIT_NAMES[item["parameter"]]
    for item in data["objectives"]:
        item["output"] = SPLIT_NAMES[item["output"]]
    road = data["road"]
    for key in ("front_rate_input", "rear_rate_input", "front_curvature_input", "rear_curvature_input"):
        road.pop(key, None)
    road.update(front_input="front.z_road", rear_input="rear.z_road", wheelbase_parameters=["body.a", "body.b"])
    return study_from_dict(data)
