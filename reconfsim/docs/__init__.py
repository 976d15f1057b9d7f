"""``python -m reconfsim docs [--check]``: the figures and tables of README.md and docs/ that the
code produces, produced by the code.

Items, each computing the numbers it shows (and, unless checking, writing its files):

- ``energy``: README's table of the energy test of Sec. 3.1 (runs ``energy`` and ``energy-high``);
- ``contacts``: README's clearance lines of the unfold and where ``on_collision = "stop"`` ends it;
- ``andrews``: README's table of the Andrews mechanism against the Test Set at three tolerances;
- ``a02``: README's figures of the IFToMM benchmark A02 against its exact solution;
- ``four_bar``: README's table of the N-four-bar through its singular passages
  (:mod:`reconfsim.mechanism.four_bar`, the runs ``tests/test_singular_passage.py`` asserts on);
- ``mission``: README's table of the built-in mission (events, closure, estimate, clearances);
- ``gains``: the built-in study ``gains``, run point by point in this process exactly as ``sweep``
  runs it (:func:`reconfsim.studies.sweep.run_point`, one BLAS thread): its two heatmaps
  ``docs/gains_settling_time.png`` and ``docs/gains_peak_torque.png`` and README's paragraph on it;
- ``replay``: ``docs/replay.png``, the unfold's end in the browser replay (Chromium through
  playwright, the test extra; without them the picture is left as it is and the command says so);
- ``peers``, ``bench_dynamics``, ``bench_runs`` (:data:`FROM_FILES`): README's tables of
  ``bench --peers`` and ``bench``, rendered from ``docs/peers.json`` and ``docs/bench.json``,
  which ``docs --measure`` (or the two benches with ``--json``) writes. Their timings are the
  machine's: the check is that README shows those files, not that a new bench gives the same
  numbers (tests/test_peers.py checks the peers' physics).

``docs/docs.json`` keeps every item's numbers; README's generated parts sit between the lines
``<!-- docs:NAME -->`` and ``<!-- /docs:NAME -->`` and are rendered from those numbers. ``--check``
recomputes the numbers without writing anything and exits 1, naming each item, when one differs
from docs.json beyond :data:`RTOL` (numbers, not pixels) or when README's parts are not the
rendering of docs.json. Wall times (keys ``wall_s``) are rendered from the same run and not
checked.
"""

from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path

from .computed import ITEMS, short_exponents
from .measured import FROM_FILES

ROOT = Path(__file__).resolve().parents[2]  # the repository (an editable install)
# Relative agreement asked of a recomputed number: every run here is deterministic on one BLAS
# thread (bit-identical on this machine); 1e-6 leaves room for another CPU's libm and BLAS.
RTOL = 1e-6
# Below this a figure is round-off (the energy test's std K ~ 4e-17 J, |Phi| ~ 1e-14, Andrews'
# q''(0) against the Test Set ~ 1e-14): another machine moves its digits, not its order of
# magnitude, so it is checked within a factor 10.
ROUNDOFF = 1e-12


def _block(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- docs:{name} -->\n)(.*?)(\n<!-- /docs:{name} -->)", re.S)


# Keys not compared: the machine's timings (rendered from the same run, never checked), the
# replay's picture status and the contacts' printed lines (see _contacts).
UNCHECKED = ("wall_s", "picture", "lines")


def _checked(value):
    """``value`` without its :data:`UNCHECKED` keys, at any depth."""
    if isinstance(value, dict):
        return {k: _checked(v) for k, v in value.items() if k not in UNCHECKED}
    if isinstance(value, list):
        return [_checked(v) for v in value]
    return value


def _close(a, b) -> bool:
    """Numbers equal to RTOL (None, strings and structure exactly)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        if max(abs(a), abs(b)) < ROUNDOFF:
            return a == b or (a * b > 0 and 1 / 10 <= a / b <= 10)
        return math.isclose(a, b, rel_tol=RTOL, abs_tol=0.0)
    return a == b


def stale(root: Path = ROOT, numbers: dict | None = None) -> list[str]:
    """What in ``root``'s docs/docs.json and README.md does not match the code: each item whose
    recomputed numbers (``numbers``, computed here if None) differ from docs.json, and each
    README part that is not the rendering of docs.json."""
    committed = json.loads((root / "docs" / "docs.json").read_text())
    if numbers is None:
        numbers = {name: make(False, root / "docs") for name, (make, _) in ITEMS.items()}
    problems = []
    for name, value in numbers.items():
        if not _close(_checked(committed.get(name, {})), _checked(value)):
            problems.append(f"docs/docs.json: {name}: the code now gives other numbers "
                            "(run: python -m reconfsim docs)")
    readme = (root / "README.md").read_text()
    for name, (_, render) in ITEMS.items():
        if render is None:
            continue
        found = _block(name).search(readme)
        if found is None:
            problems.append(f"README.md: no <!-- docs:{name} --> part")
        elif name in committed and found.group(2) != short_exponents(render(committed[name])):
            problems.append(f"README.md: docs:{name}: not what docs/docs.json renders "
                            "(run: python -m reconfsim docs)")
    for name, (file, render) in FROM_FILES.items():
        found = _block(name).search(readme)
        source = root / "docs" / file
        if found is None:
            problems.append(f"README.md: no <!-- docs:{name} --> part")
        elif not source.is_file():
            problems.append(f"docs/{file}: missing (README's docs:{name} part is rendered from it)")
        elif found.group(2) != render(json.loads(source.read_text())):
            problems.append(f"README.md: docs:{name}: not what docs/{file} renders "
                            "(run: python -m reconfsim docs)")
    return problems


def write(root: Path = ROOT) -> dict:
    """Compute every item, write its files, docs/docs.json and README's parts; returns the
    numbers."""
    from ..output.store import write_json

    docs = root / "docs"
    numbers = {name: make(True, docs) for name, (make, _) in ITEMS.items()}
    old = docs / "docs.json"
    if "picture" in numbers["replay"] and numbers["replay"]["picture"] != "written" \
            and old.is_file():  # the picture was not redrawn: keep the numbers it shows
        numbers["replay"] = json.loads(old.read_text()).get("replay", numbers["replay"])
    readme = (root / "README.md").read_text()
    rendered = {name: short_exponents(render(numbers[name]))
                for name, (_, render) in ITEMS.items() if render is not None}
    for name, (file, render) in FROM_FILES.items():
        if (docs / file).is_file():
            rendered[name] = render(json.loads((docs / file).read_text()))
    for name, text in rendered.items():
        readme, n = _block(name).subn(lambda m, t=text: m.group(1) + t + m.group(3), readme)
        if n != 1:  # before anything is written: docs.json and README stay a pair
            raise RuntimeError(f"README.md: expected one <!-- docs:{name} --> part, found {n} "
                               f"(a part is the line <!-- docs:{name} -->, at least one line, "
                               f"and <!-- /docs:{name} -->)")
    write_json(old, numbers)
    tmp = root / "README.md.tmp"
    tmp.write_text(readme)
    tmp.replace(root / "README.md")
    return numbers


def measure(root: Path = ROOT) -> int:
    """Run ``bench`` and ``bench --peers`` into docs/bench.json, docs/peers.json and
    docs/peers.png (about 5 minutes; run on a quiet machine). Returns the first non-zero exit."""
    from .. import bench
    from ..peers import compare

    docs = root / "docs"
    code = bench.bench_command(json_path=docs / "bench.json")
    return code or compare.main(json_path=docs / "peers.json", figure=docs / "peers.png")


def docs_command(check: bool, measure_first: bool = False) -> int:
    """The CLI: write (0), or check (0 when current, 1 with one line per stale item); with
    ``measure_first``, run the benches first (:func:`measure`)."""
    if not (ROOT / "README.md").is_file() or not (ROOT / "docs").is_dir():
        print(f"error: {ROOT}: no README.md and docs/ here: the docs command works on a "
              "checkout of the repository (an editable install)", file=sys.stderr)
        return 2
    if measure_first:
        if check:
            print("error: docs: --measure writes the benches' files; --check only reads them",
                  file=sys.stderr)
            return 2
        code = measure()
        if code:
            return code
    if check:
        problems = stale()
        for line in problems:
            print(f"stale: {line}")
        print("docs: current" if not problems else f"docs: {len(problems)} stale")
        return 1 if problems else 0
    numbers = write()
    print(f"docs: wrote docs/docs.json, README.md's parts and the figures; replay.png "
          f"{numbers['replay'].get('picture', '')}")
    return 0

