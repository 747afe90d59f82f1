"""The house rules, held on the source: no import circle, argparse only at the door, a few
modules a folder, a reason beside every import made inside a function, and every dotted
name the docs and docstrings give still there."""

from __future__ import annotations

import ast
import fnmatch
import importlib
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("ff_gym", "baselines", "hardware")
ARGPARSE_DOORS = (  # where argv is read: the commands, their shared types, the emulator process
    "baselines/commands/*.py",
    "hardware/commands/*.py",
    "ff_gym/arguments.py",
    "hardware/emulator.py",  # the emulator process's own entry (python -m hardware.emulator)
)
MAX_MODULES = 8  # per folder of baselines/ and hardware/ (ff_gym keeps its flat core)


def _modules() -> dict[str, Path]:
    modules = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            modules[name.removesuffix(".__init__")] = path
    return modules


MODULES = _modules()


def _project_module(name: str) -> str | None:
    """The project module that importing `name` names (a module or a name in one)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(path: Path) -> list[tuple[ast.stmt, list[str], bool]]:
    """Each import statement of `path`: (node, the names it imports, inside a function)."""
    found = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inside = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.Import):
                found.append((child, [alias.name for alias in child.names], in_function))
            elif isinstance(child, ast.ImportFrom) and child.module and not child.level:
                names = [child.module, *(f"{child.module}.{a.name}" for a in child.names)]
                found.append((child, names, in_function))
            visit(child, inside)

    visit(ast.parse(path.read_text()), False)
    return found


def _graph() -> dict[str, set[str]]:
    graph = {}
    for name, path in MODULES.items():
        targets = set()
        for _, names, _ in _imports(path):
            targets |= {_project_module(n) for n in names if n.split(".")[0] in PACKAGES}
        graph[name] = {t for t in targets if t and t != name}
    return graph


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    circles = []

    def connect(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for other in graph[node]:
            if other not in index:
                connect(other)
                low[node] = min(low[node], low[other])
            elif other in stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            component = []
            while (member := stack.pop()) != node:
                component.append(member)
            if component:
                circles.append(sorted([node, *component]))

    for node in graph:
        if node not in index:
            connect(node)
    return circles


def _relative(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def test_no_module_imports_itself_through_others():
    assert _circles(_graph()) == []


CORE_FOLDERS = {"ff_gym.tasks"}  # folders of ff_gym's core: the env imports them, they it


def _wing(module: str) -> str:
    """The wing of `module`: its folder below a package (``baselines.control``), else the
    module itself (``hardware.deploy``); ff_gym's flat core with its task package is one
    wing."""
    parts = module.split(".")
    if ".".join(parts[:2]) in CORE_FOLDERS:
        return parts[0]
    if len(parts) > 2 or (len(parts) == 2 and (ROOT / parts[0] / parts[1]).is_dir()):
        return ".".join(parts[:2])
    return parts[0] if parts[0] == "ff_gym" else module


def test_wings_only_import_downward():
    wings: dict[str, set[str]] = {}
    for module, targets in _graph().items():
        wing = _wing(module)
        wings.setdefault(wing, set()).update(_wing(t) for t in targets if _wing(t) != wing)
    for targets in list(wings.values()):
        for target in targets:
            wings.setdefault(target, set())
    assert _circles(wings) == []


def test_argparse_is_read_only_at_the_door():
    outside = []
    for path in MODULES.values():
        if any(fnmatch.fnmatch(_relative(path), door) for door in ARGPARSE_DOORS):
            continue
        text = path.read_text()
        uses = any("argparse" in names[0] for _, names, _ in _imports(path))
        if uses or "Namespace" in text:
            outside.append(_relative(path))
    assert outside == []


def test_every_import_inside_a_function_says_why():
    silent = []
    for path in MODULES.values():
        lines = path.read_text().splitlines()
        for node, names, in_function in _imports(path):
            if not in_function:
                continue
            first = node.lineno - 1  # a run of imports shares the reason above its first
            while (
                lines[first - 1].strip().startswith(("import ", "from "))
                or not lines[first - 1].strip()
            ):
                first -= 1
            said = lines[first - 1 : node.end_lineno]
            if not any("#" in line for line in said):
                silent.append(f"{_relative(path)}:{node.lineno} {names[0]}")
    assert silent == []


def test_a_folder_of_baselines_or_hardware_holds_a_few_modules():
    crowded = {}
    for package in ("baselines", "hardware"):
        for folder in [ROOT / package, *(p for p in (ROOT / package).rglob("*") if p.is_dir())]:
            modules = [
                p for p in folder.glob("*.py") if p.name not in ("__init__.py", "__main__.py")
            ]
            if len(modules) > MAX_MODULES:
                crowded[_relative(folder)] = len(modules)
            if modules:
                init = (folder / "__init__.py").read_text()
                docstring = ast.get_docstring(ast.parse(init))
                assert docstring, f"{_relative(folder)}/__init__.py says nothing of its job"
    assert crowded == {}


DOTTED = re.compile(r"`((?:ff_gym|baselines|hardware)(?:\.[A-Za-z_]\w*)+)`")
NOT_OBJECTS = {"ff_gym.commands"}  # the entry-point group the hardware commands join


def _resolves(dotted: str) -> bool:
    """Whether `dotted` names a module, or a name (or a protocol's annotated field) in one."""
    parts = dotted.split(".")
    for split in range(len(parts), 0, -1):
        module_name = ".".join(parts[:split])
        if _project_module(module_name) != module_name:
            continue
        found: object = importlib.import_module(module_name)
        for name in parts[split:]:
            if not hasattr(found, name):
                return name in getattr(found, "__annotations__", {})
            found = getattr(found, name)
        return True
    return False


def test_every_dotted_name_in_the_docs_and_docstrings_resolves():
    pages = [ROOT / "README.md", *(ROOT / "docs").rglob("*.md"), *(ROOT / "hardware").glob("*.md")]
    sources = [*pages, *MODULES.values(), *(ROOT / "benchmarks").glob("*.py")]
    stale = {
        f"{_relative(path)}: {name}"
        for path in sources
        for name in set(DOTTED.findall(path.read_text()))
        if name not in NOT_OBJECTS and not _resolves(name)
    }
    assert sorted(stale) == []


REPOSITORY_PATH = re.compile(
    r"(?<![\w./-])((?:ff_gym|baselines|hardware|tests|docs|benchmarks|notebooks)/[\w./-]*"
    r"(?:\.(?:py|md|toml|json|csv|ipynb|txt|npy|msg)|/))(?![\w*])"
)


def test_every_repository_path_the_docs_and_code_give_exists():
    pages = [ROOT / "README.md", *(ROOT / "docs").rglob("*.md"), *(ROOT / "hardware").glob("*.md")]
    sources = [*pages, *MODULES.values(), *(ROOT / "benchmarks").glob("*.py")]
    sources += (ROOT / "tests").rglob("*.py")
    missing = {
        f"{_relative(path)}: {name}"
        for path in sources
        for name in set(REPOSITORY_PATH.findall(path.read_text()))
        if "NAME" not in name and not (ROOT / name).exists()
    }
    assert sorted(missing) == []
