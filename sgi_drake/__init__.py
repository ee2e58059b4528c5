"""sgi-drake: Sequential Grasp Improvement by sensitivity analysis, on Drake.

The package imports lazily: ``import sgi_drake`` is cheap, and pydrake's modules load
only when a function that needs them is first used.

    scenario = sgi_drake.load_scenario("diagrams/cylinder.yaml")
    ev = sgi_drake.evaluate(scenario, scenario.initial_parameters)
    s = sgi_drake.sensitivity(scenario, scenario.initial_parameters)
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "load_scenario": "scenario",
    "Scenario": "scenario",
    "ScenarioError": "scenario",
    "evaluate": "evaluation",
    "sensitivity": "sensitivities",
    "solve_gfo": "gfo",
    "GfoSolver": "gfo",
    "add_grasp_force_optimization": "gfo",
    "certify": "gfo",
    "Grasp": "grasp",
    "hold_check": "hold",
    "hold_check_directions": "hold",
    "ObjectSpec": "objects.spec",
    "build_object": "objects.spec",
    "load_object_file": "scenario",
    "find_initial_grasp": "grasp_search",
    "run_sgi": "sgi",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        module = importlib.import_module(f".{_EXPORTS[name]}", __name__)
        return getattr(module, name)
    raise AttributeError(f"module 'sgi_drake' has no attribute {name!r}")
