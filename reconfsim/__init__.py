"""reconfsim: a Pinocchio-based simulator of a 6-DOF reconfigurable space manipulator.

Paper: Merat, Aghili, Su, "Modeling, Control and Simulation of a 6-DOF Reconfigurable Space
Manipulator with Lockable Cylindrical Joints". Corrections: docs/PHYSICS.md.

The library's entry points, one per command: :func:`run` (a scenario of any kind: a single run
of the docked arm, a mission, a mechanism), :func:`plan`, :func:`sweep`,
:func:`write_replay_html`, :func:`read_result`, :func:`load_scenario` and :func:`bench_peers`.
Importing the package defines these names only: each is imported on first use (PEP 562), so
``python -m reconfsim`` has its Ctrl-C handlers in place before numpy, Pinocchio and numba load.

Layers, each importing only from those before it (tests/test_layout.py checks the rule):
``core`` (errors, TOML validation, caches, checkpoints, small dense algebra, integrators),
``chain`` (closures, the projection method, the stepping loop, any mechanism), ``arm`` (the
reconfigurable arm: model, dock, controller, estimator, closed loop, clearance, motions),
``output`` (result folders, figures, replay), ``scenarios`` (the files of every kind), ``runs``
(the one pipeline), the kinds of run ``docked``, ``mission`` and ``mechanism``, :mod:`.api`
(``run`` for any kind), ``planning`` and ``studies``; the measuring commands ``bench`` and
``peers``; ``docs``; then the command line.
"""

# name -> the module that defines it (and, after a colon, its name there)
_EXPORTS = {
    "ArmDescription": "arm.description", "CANONICAL": "arm.description", "Arm": "arm.model",
    "canonical_theta0": "arm.model", "expand_urdf": "arm.model", "load_arm": "arm.model",
    "DIRECTIONS": "arm.dock", "DockConstraint": "arm.dock",
    "ClosedLoop": "arm.closed_loop", "ControlLaw": "arm.closed_loop",
    "DigitalControl": "arm.digital", "Sensors": "arm.digital", "JointFriction": "arm.friction",
    "SampledLoop": "arm.sampled_loop",
    "Closure": "chain.closures", "ClosureSet": "chain.closures",
    "ClosedChainDynamics": "chain.dynamics",
    "projected_acceleration": "chain.projection:closed_chain_acceleration",
    "projector": "chain.projection",
    "IntegratorSettings": "chain.stepping", "Trajectory": "chain.stepping",
    "simulate": "chain.stepping",
    "ProximalWeld": "chain.oracles", "kkt_acceleration": "chain.oracles",
    "ReconfsimError": "core.errors", "SingularConfigurationError": "core.errors",
    "Experiment": "docked.experiment", "prepare": "docked.experiment",
    "diagnose": "docked.experiment",
    "Scenario": "scenarios.arm", "builtin_names": "scenarios.load",
    "load_scenario": "scenarios.load:load",
    "RunResult": "runs.pipeline", "run": "api", "format_summary": "api",
    "plan": "planning.report:plan_scenario",
    "sweep": "studies.sweep",
    "Result": "output.store", "read_result": "output.store",
    "write_replay_html": "output.replay.viewer",
    "bench_peers": "peers.compare",
}


def __getattr__(name: str):
    where = _EXPORTS.get(name)
    if where is None:
        raise AttributeError(f"module 'reconfsim' has no attribute {name!r}")
    from importlib import import_module

    module, _, attr = where.partition(":")
    value = getattr(import_module(f".{module}", __name__), attr or name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


__version__ = "0.1.0"

__all__ = sorted(_EXPORTS) + ["__version__"]
