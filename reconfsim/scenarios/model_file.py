"""A scenario's model file: a URDF or xacro named by a ``file`` key (shipped in
``reconfsim/models`` or a path relative to the scenario file) with its xacro ``args``, read
and checked once at load. The mechanisms' ``[model]`` table and an arm's ``[arm]`` table both
name their model this way."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..arm.model import read_urdf, xacro_defaults
from ..core.errors import ReconfsimError
from ..core.validation import Fields


def read_model_file(table: Fields, folder: Path) -> tuple[str, Path, dict]:
    """(the checked URDF text, the file's path, the xacro arguments) of ``table``'s ``file``
    and ``args`` keys; errors name them (``model.file``, ``arm.args.x``)."""
    src = table.src
    if "file" not in table:
        raise ReconfsimError.at(src, table.at("file"), "required: a .urdf or .xacro file")
    name = table.read("file")
    shipped = Path(str(resources.files("reconfsim.models") / name))
    path = shipped if shipped.is_file() and "/" not in name else folder / name
    if not path.is_file():
        raise ReconfsimError.at(src, table.at("file"), f"no such file {name!r} (neither in "
                                "reconfsim/models nor next to the scenario)")
    args = table.get("args", {})
    if path.name.endswith(".xacro"):
        # named here, by the scenario's key, not by the xacro file; expanded as written (an
        # integer stays one)
        table.read("args", {}, sorted(xacro_defaults(path)), f"none ({name} declares no "
                   "<xacro:arg>)")
    return read_urdf(path, args, src, table.at("file"), table.at("args")), path, dict(args)
