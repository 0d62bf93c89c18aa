"""The packages' layering (issue: the simulator used the binding's underscore names and
host tools): avc.binding and avc.native are the lower layer; the simulator builds only on
them; host tools build on both. Read from the sources with ast, so a new import that
breaks the layering fails here."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SIM = ROOT / "sim" / "avc_sim"
HOST = ROOT / "host" / "avc"
BINDING = HOST / "binding"


def imports(path: Path, package: str, root: Path = ROOT) -> list[tuple[str, list[str]]]:
    """(absolute module, imported names) of every import in the file, wherever it stands."""
    parts = [package, *path.relative_to(root / ("sim" if package == "avc_sim" else "host") / package).parts[:-1]]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = parts[: len(parts) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.append((module, [alias.name for alias in node.names]))
    return out


def test_the_simulator_builds_only_on_the_binding() -> None:
    allowed = ("avc.binding", "avc.native")
    bad = [
        (path.name, module)
        for path in SIM.glob("*.py")
        for module, _ in imports(path, "avc_sim")
        if (module == "avc" or module.startswith("avc.")) and not module.startswith(allowed)
    ]
    assert bad == []


def test_the_binding_imports_no_tool_and_no_simulator() -> None:
    allowed = ("avc.binding", "avc.native", "avc.inputs", "avc.schema")
    bad = [
        (path.name, module)
        for path in BINDING.glob("*.py")
        for module, _ in imports(path, "avc")
        if module.startswith(("avc.", "avc_sim")) and not module.startswith(allowed)
    ]
    assert bad == []


def test_no_underscore_name_crosses_a_package() -> None:
    crossing = []
    for package, base in (("avc_sim", SIM), ("avc", HOST)):
        for path in base.rglob("*.py"):
            for module, names in imports(path, package):
                other = module.split(".")[0]
                if other in ("avc", "avc_sim") and other != package:
                    crossing += [(path.name, module, n) for n in names if n.startswith("_") and not n.startswith("__")]
    assert crossing == []


def test_the_checks_see_imports_at_every_depth(tmp_path: Path) -> None:
    # The reader resolves relative imports and finds imports inside functions: a sim-style
    # file importing a host tool from a function, and a relative import, are both seen.
    fake = tmp_path / "sim" / "avc_sim"
    fake.mkdir(parents=True)
    (fake / "x.py").write_text("def f():\n    from avc.cases import evaluate\nfrom .runner import run\n")
    found = [m for m, _ in imports(fake / "x.py", "avc_sim", tmp_path)]
    assert "avc.cases" in found and "avc_sim.runner" in found
