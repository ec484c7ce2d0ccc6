"""The package's layers (ARCHITECTURE.md, "Layers"), checked over the import graph.

Every module of biaxcli is parsed with ``ast``; every import it makes, at module level or inside a
function, must come from its own layer or a layer below.  A function-local import is allowed only
where it saves start-up time: in the CLI (``biax --help`` and each command load only what they
use) and for the heavy or optional packages in :data:`LAZY`, with a comment on the line or the line
above saying so.  A plain test rather than import-linter: no new dependency, and it sees
function-local imports, which are what hid the old cycle pipeline -> stages.load -> report -> pipeline.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "biaxcli"

#: bottom to top; a module belongs to the layer of the longest prefix that names it
LAYERS = (
    ("foundation", ("biaxcli", "biaxcli.errors", "biaxcli.config", "biaxcli.stages.registry", "biaxcli.lock",
                    "biaxcli.safefile", "biaxcli.cpustat")),
    ("engine", ("biaxcli.engine",)),
    ("over the engine", ("biaxcli.guard", "biaxcli.scenes", "biaxcli.h5schema", "biaxcli.checkpoint",
                         "biaxcli.bench")),
    ("stages", ("biaxcli.stages",)),
    ("pipeline", ("biaxcli.pipeline",)),
    ("report", ("biaxcli.report",)),
    ("sweep, study, api", ("biaxcli.sweep", "biaxcli.study", "biaxcli.api")),
    ("cli", ("biaxcli.cli",)),
)

#: third-party packages a module may import inside a function, to keep them off the start-up path
LAZY = ("matplotlib", "distributed", "dask", "rich", "numpy")

#: function-local imports still to be moved by the owners of those files (issue 15, point 1);
#: (module, imported module) pairs.  Empty this as they go.
PENDING: set = set()


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def layer(module: str) -> int | None:
    best, rank = -1, None
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best:
                best, rank = len(p), i
    return rank


def imports(module: str) -> list[tuple[str, int, bool]]:
    """(imported module, line, inside a function) for every import of ``module``."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(), str(path))
    here = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out = []

    def visit(node, local):
        for child in ast.iter_child_nodes(node):
            inner = local or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                out.extend((a.name, child.lineno, local) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = here.split(".")
                    base = base[: len(base) - child.level + 1]
                    src = ".".join(base + ([child.module] if child.module else []))
                else:
                    src = child.module
                for a in child.names:
                    sub = f"{src}.{a.name}"
                    out.append((sub if sub in MODULES or (PACKAGE.parent / sub.replace(".", "/")).is_dir()
                                else src, child.lineno, local))
            visit(child, inner)

    visit(tree, False)
    return out


def test_every_module_has_a_layer():
    assert not [m for m in MODULES if layer(m) is None]


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_only_from_its_layer_or_below(module):
    mine = layer(module)
    wrong = [f"line {line}: {target} ({LAYERS[layer(target)][0]})" for target, line, _ in imports(module)
             if target.startswith("biaxcli") and layer(target) > mine]
    assert not wrong, f"{module} ({LAYERS[mine][0]}) imports from a layer above it: {wrong}"


@pytest.mark.parametrize("module", sorted(MODULES))
def test_function_local_imports_only_where_they_save_start_up(module):
    if layer(module) == len(LAYERS) - 1:  # the CLI
        return
    lines = MODULES[module].read_text().splitlines()
    wrong = []
    for target, line, local in imports(module):
        if not local or (module, target) in PENDING:
            continue
        commented = "#" in lines[line - 1] or lines[line - 2].lstrip().startswith("#")
        if not (target.split(".")[0] in LAZY or target == "biaxcli.report.figures") or not commented:
            wrong.append(f"line {line}: {target}")
    assert not wrong, (f"{module}: function-local imports that save no start-up time (or lack the comment "
                       f"saying so): {wrong}")


def test_the_old_cycle_is_gone():
    """pipeline -> stages.load -> report.snapshots -> pipeline: the snapshots are the stages' now."""
    assert "biaxcli.report.snapshots" not in MODULES
    assert not [t for t, _, _ in imports("biaxcli.stages.load") if t.startswith("biaxcli.report")]
