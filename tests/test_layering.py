"""Package layering: nothing below sim imports it at module level (issue 12's "Also")."""

import ast
from pathlib import Path

import vdock

ROOT = Path(vdock.__file__).parent


def _module_imports(path: Path) -> set[str]:
    """Modules imported at module level (not inside functions: a driver factory may pick sim by name)."""
    tree = ast.parse(path.read_text())
    out = set()
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def test_vision_control_calibration_do_not_import_sim():
    offenders = []
    for pkg in ("vision", "control", "calibration"):
        for f in (ROOT / pkg).glob("*.py"):
            bad = [m for m in _module_imports(f) if m == "vdock.sim" or m.startswith("vdock.sim.")]
            if bad:
                offenders.append(f"{pkg}/{f.name}: {bad}")
    for f in ROOT.glob("*.py"):
        bad = [m for m in _module_imports(f) if m.startswith("vdock.sim")]
        if bad and f.name not in ("cli.py",):
            offenders.append(f"{f.name}: {bad}")
    assert not offenders, offenders
