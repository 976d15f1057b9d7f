"""``--set`` for missions: ``TABLE.KEY=VALUE`` for a mission's tables and ``phase[N].KEY=VALUE``
for its N-th ``[[phase]]`` (README.md, "Mission"), applied to the parsed file before
:func:`reconfsim.scenarios.mission.from_dict` checks every value as the file's."""

from __future__ import annotations

from ..arm.model import default_model_path, xacro_defaults
from ..core.errors import ReconfsimError
from ..core.validation import Table, one_of, parse_override, show
from .mission import MISSION, PHASES


def apply_override(raw: dict, item: str, src: str) -> None:
    """Apply one ``--set`` to a mission's parsed table: ``TABLE.KEY=VALUE`` for its tables
    (``sim.dt=0.01``, ``dock.capture.position=0.01``, ``initial.docked=true``, ``model.ARG=...``)
    and ``phase[N].KEY=VALUE`` for phase N of the file (counted from 0), e.g.
    ``phase[3].duration=40`` or ``phase[3].target.L1=1.5``. A key the mission does not have is
    the one-line error, naming ``--set``; the values are checked as the file's."""
    parts, value = parse_override(item, src)
    head, key = parts[0], ".".join(parts)
    phases = raw.get("phase") if isinstance(raw.get("phase"), list) else []
    indices = (f"phase[0] .. phase[{len(phases) - 1}]" if phases
               else "none (the file has no [[phase]] tables)")
    if head.startswith("phase"):
        index = head[len("phase"):]
        digits = index[1:-1]
        # ASCII digits only: str.isdigit also accepts "²" (which int() refuses) and "٣" (which
        # int() reads as 3)
        if not (index.startswith("[") and index.endswith("]") and digits.isascii()
                and digits.isdigit()):
            raise ReconfsimError.at("--set", key, "name a phase by its index in ASCII digits, "
                                    f"phase[N].KEY, e.g. phase[0].duration=8; allowed: {indices}")
        n = int(digits)
        if n >= len(phases) or not isinstance(phases[n], dict):
            raise ReconfsimError.at("--set", head, f"no such phase in {src}; allowed: {indices}")
        kind = phases[n].get("kind")
        table = PHASES.get(kind) if isinstance(kind, str) else None
        allowed = [k for k in table.fields if k != "kind"] if table else ["name"]
        if len(parts) < 2 or parts[1] not in allowed:
            raise ReconfsimError.at("--set", key, f"phase[{n}] is a {show(kind)} phase: its "
                                    "keys are " + ", ".join(allowed))
        node, rest = phases[n], parts[1:]
    else:
        top = [k for k in MISSION.fields if k != "phase"]
        if head not in top:
            raise ReconfsimError.at("--set", head, "unknown key; allowed: " + ", ".join(top)
                                    + f", {indices}")
        inner = MISSION.fields[head]
        if len(parts) > 1 and head == "model":
            names = sorted(xacro_defaults(default_model_path()))
            if parts[1] not in names:
                raise ReconfsimError.at("--set", ".".join(parts[:2]), "unknown key; allowed: "
                                        + one_of(names))
        elif len(parts) > 1 and isinstance(inner, Table) and parts[1] not in inner.fields:
            raise ReconfsimError.at("--set", ".".join(parts[:2]), inner.unknown(parts[1]))
        node, rest = raw, parts
    for part in rest[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ReconfsimError.at(src, key, "is not a table")
    node[rest[-1]] = value
