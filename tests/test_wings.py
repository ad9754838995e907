"""The house rule of cpod_common's wings (docs/architecture.md): a lower wing never imports an upper one, and
no two modules import each other, even through others.

Read from the source (ast, nothing executed): every import of every module, those inside functions too.
"""

import ast
from pathlib import Path

import cpod_common

PACKAGE = Path(cpod_common.__file__).parent
ROOT_HELPERS = {"command_line", "out_folder"}  # at the package's root: any wing may import them
# wing -> what its modules may import of cpod_common besides themselves and the root helpers
MAY_IMPORT = {
    "root": set(),
    "wire": set(),
    "world": {"wire.messages"},
    "planning": {"world", "wire.messages"},
    "runner": {"wire", "world", "planning"},
}
WINGS = ("wire", "world", "planning", "runner")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def is_package(name: str, known: dict[str, Path]) -> bool:
    return name in known and known[name].name == "__init__.py"


def imports_of(name: str, path: Path, known: dict[str, Path]) -> list[tuple[int, str]]:
    """(line, module of cpod_common imported) for every import in ``path``."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "cpod_common"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "cpod_common":
                continue
            # ``from package import module`` imports that module; ``from module import name`` the module
            subs = [f"{target}.{a.name}" for a in node.names if is_package(target, known) and f"{target}.{a.name}" in known]
            out += [(node.lineno, s) for s in subs] or [(node.lineno, target)]
    return out


def wing_of(name: str) -> str:
    parts = name.split(".")
    if len(parts) == 1 or parts[1] in ROOT_HELPERS:
        return "root"
    return parts[1]


def allowed(importer: str, imported: str) -> bool:
    wing, target = wing_of(importer), wing_of(imported)
    if target in (wing, "root"):  # its own wing, the package or a root helper (which import nothing of cpod)
        return True
    rel = imported.split(".", 1)[1]
    return any(rel == m or rel.startswith(m + ".") for m in MAY_IMPORT[wing])


def test_every_module_sits_in_a_wing():
    known = modules()
    stray = sorted(n for n in known if wing_of(n) == "root" and n != "cpod_common"
                   and n.split(".")[1] not in ROOT_HELPERS)
    assert stray == [], f"modules outside the wings {WINGS}: {stray}"
    assert {n.split(".")[1] for n in known if n.count(".") >= 1 and wing_of(n) != "root"} == set(WINGS)
    for wing in WINGS:
        doc = ast.get_docstring(ast.parse((PACKAGE / wing / "__init__.py").read_text()))
        assert doc and "May import" in doc, f"cpod_common/{wing}/__init__.py: say what the wing is and may import"


def test_no_lower_wing_imports_an_upper_one():
    known = modules()
    wrong = []
    for name, path in known.items():
        for line, imported in imports_of(name, path, known):
            if not allowed(name, imported):
                wrong.append(f"{path.relative_to(PACKAGE.parent)}:{line}: {wing_of(name)} imports {imported}")
    assert wrong == [], "\n".join(wrong)


def test_the_root_helpers_import_nothing_of_cpod():
    known = modules()
    for name in ("cpod_common." + h for h in sorted(ROOT_HELPERS)):
        assert imports_of(name, known[name], known) == [], name


def test_no_module_of_cpod_common_imports_the_services():
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else [])
            assert not any(n.split(".")[0] in ("services", "benchmarks", "tests") for n in names), path


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index, low, on, stack, found = {}, {}, set(), [], []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_circle_finder_finds_a_circle():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circles():
    known = modules()
    # a package's own __init__ importing its modules is no circle of theirs: an edge into a package stands for
    # its __init__ only when the importer is outside it
    graph = {name: {m for _, m in imports_of(name, path, known) if m != name and m in known
                    and not (name.startswith(m + ".") and is_package(m, known))}
             for name, path in known.items()}
    assert circles(graph) == []
