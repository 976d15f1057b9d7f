"""README's parts rendered from the files the measuring commands write: ``bench --json`` into
docs/bench.json and ``bench --peers --json`` into docs/peers.json (:data:`FROM_FILES`). Their
timings are the machine's, so ``docs --check`` checks that README shows those files, not that a
new bench would give them again."""

from __future__ import annotations

from typing import Callable

from .computed import short_exponents


def _render_peers(n: dict) -> str:
    """README's table of ``bench --peers`` (docs/peers.json)."""
    v, mc = n["versions"], n["model_checks"]
    free = {(r["peer"], r["value"]): r for r in n["free"]["rows"]}
    driven = {(r["peer"], r["value"]): r for r in n["driven"]["rows"]}

    def cell(r, key, fmt=".1e"):
        if r is None or "error" in r:
            return "failed"
        value = r.get(key)
        return "–" if value is None or value != value else format(value, fmt)

    lines = [f"`python -m reconfsim bench --peers` ({n['duration_s']:g} s simulated per run; "
             f"{n['machine']['cpu']}, {n['machine']['cpus']} CPUs; Python {v['python']}, "
             f"pin {v['pin']}, MuJoCo {v['mujoco']}, Drake {v['drake']}, numpy {v['numpy']}, "
             f"scipy {v['scipy']}). The peers' models: mass matrices at 3 random configurations "
             f"within {max(mc['mujoco_mass_matrix'], mc['drake_mass_matrix']):.0e} of "
             "Pinocchio's, the EE at the docked start on the dock pose within "
             f"{max(mc[k] for k in mc if 'dock' in k):.0e}. Driven reference: "
             f"{n['driven']['reference']} (Pinocchio's constraintDynamics under the same RK4 is "
             f"{n['driven']['reference_vs_pinocchio']:.0e} from it). Cost: wall time per "
             "simulated second as a ratio to reconfsim's Radau at rtol 1e-5 "
             f"({n['free']['reconfsim_radau_wall_per_simulated_s'] * 1e3:.1f} ms free, "
             f"{n['driven']['reconfsim_radau_wall_per_simulated_s'] * 1e3:.1f} ms driven).",
             "",
             "| peer | step or rtol | free: std K/K0 | free: max \\|Φ\\| [m, rad] | free: cost "
             "| driven: max \\|ψ − ψ_ref\\| | driven: max \\|Φ\\| [m, rad] | driven: cost |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for key, f in free.items():
        d = driven.get(key)
        setting = (f"{f['value'] * 1e3:g} ms" if f["setting"] == "step" else f"{f['value']:g}")
        psi = ("(reference)" if d is not None and d.get("max_psi_error") == 0.0
               else cell(d, "max_psi_error"))
        lines.append(
            f"| {f['peer']} | {setting} | {cell(f, 'std_K_over_K0')} | "
            f"{cell(f, 'max_phi_position_m')}, {cell(f, 'max_phi_orientation_rad')} | "
            f"{cell(f, 'cost_ratio', '.2g')} | {psi} | {cell(d, 'max_phi_position_m')}, "
            f"{cell(d, 'max_phi_orientation_rad')} | {cell(d, 'cost_ratio', '.2g')} |")
    notes = n.get("not_dominated", [])
    lines += ["", "Points of a peer that no reconfsim point beats (as accurate or more, at a cost as "
              f"low or lower): {len(notes)}" + (":" if notes else ".")]
    lines += [f"- {note}" for note in notes]
    return short_exponents("\n".join(lines))


def _printed(print_part: Callable[[dict], None], result: dict) -> str:
    """What one of bench's print functions prints for ``result``."""
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        print_part(result)
    return out.getvalue().rstrip("\n")


def _render_bench_dynamics(n: dict) -> str:
    from .. import bench

    m = n["machine"]
    return "\n".join([
        f"Measured by `python -m reconfsim bench --json docs/bench.json` on {m['cpu']} "
        f"({m['cpus']} CPUs), Python {m['python']}, pin {m['pin']}, numpy {m['numpy']}, scipy "
        f"{m['scipy']}, numba {m['numba']} (load average {n['sweep']['load_average']:.2f} before "
        "its sweep section), as printed:", "", "```", _printed(bench.print_dynamics, n), "```"])


def _render_bench_runs(n: dict) -> str:
    from .. import bench

    return "\n".join(["```", _printed(bench.print_runs, n), _printed(bench.print_targets, n),
                      "```"])


# README parts rendered from a file a measuring command writes (machine-dependent: not
# recomputed by --check, which checks that README's part is that file's rendering)
FROM_FILES: dict[str, tuple[str, Callable[[dict], str]]] = {
    "peers": ("peers.json", _render_peers),  # python -m reconfsim bench --peers --json ...
    "bench_dynamics": ("bench.json", _render_bench_dynamics),  # ... bench --json ...
    "bench_runs": ("bench.json", _render_bench_runs),
}


