"""The build's one compiled part: sim_plant/kernel.py compiled by Cython as
``sim_plant._kernel_c`` (the C types of its locals in kernel.pxd), everything else is in
pyproject.toml. The kernel's sources are copied to build/cython with their SHA-256
appended as ``SOURCE_SHA256``, so that the plant uses the compiled module only while it
matches the sources beside it (``sim_plant.drivetrain.load_kernel``). Optional: without
Cython or a C compiler the package installs and runs the Python kernel."""

from __future__ import annotations

import ast
import hashlib
import sys
from pathlib import Path

from setuptools import Extension, setup

HERE = Path(__file__).parent
PACKAGE = HERE / "sim_plant"
BUILD = HERE / "build" / "cython" / "sim_plant"


def kernel_sources() -> tuple[str, ...]:
    """``KERNEL_SOURCES`` as sim_plant/drivetrain.py names them (read, not imported: the
    build has no numpy)."""
    tree = ast.parse((PACKAGE / "drivetrain.py").read_text(encoding="utf-8"))
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "KERNEL_SOURCES" for t in node.targets):
            return tuple(ast.literal_eval(node.value))
    raise SystemExit("sim_plant/drivetrain.py: no KERNEL_SOURCES")


def _write_if_changed(path: Path, text: str) -> None:
    if not path.is_file() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")


def extensions() -> list[Extension]:
    try:
        from Cython.Build import cythonize
    except ImportError:
        sys.stderr.write("Cython is not installed: the plant will use the Python kernel\n")
        return []
    names = kernel_sources()
    digest = hashlib.sha256()
    for name in names:
        digest.update((PACKAGE / name).read_bytes())
    BUILD.mkdir(parents=True, exist_ok=True)
    for name in names:
        text = (PACKAGE / name).read_text(encoding="utf-8")
        if name.endswith(".py"):
            text += f'\nSOURCE_SHA256 = "{digest.hexdigest()}"\n'
        _write_if_changed(BUILD / name.replace("kernel", "_kernel_c"), text)
    source = BUILD / "_kernel_c.py"
    built = cythonize(
        [Extension("sim_plant._kernel_c", [str(source.relative_to(HERE))])],
        # the package's folder under build/cython on the include path, for Cython to find
        # the module's .pxd by its full name (sim_plant/_kernel_c.pxd)
        include_path=[str(BUILD.parent)],
        compiler_directives={"language_level": 3, "annotation_typing": False}, quiet=True)
    for ext in built:  # cythonize() makes new Extensions without the template's ``optional``
        ext.optional = True  # no C compiler: setuptools warns and the wheel has no module
    return list(built)


setup(ext_modules=extensions())
