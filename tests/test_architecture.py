"""The architecture's rules, read from the source with ``ast`` (docs/architecture.md, "Layers").

* Layers point one way: ``stimuli`` imports neither ``experiment`` nor ``analysis``;
  ``experiment`` may import ``stimuli``; ``analysis`` may import both.  Lazy imports
  inside functions count: a lazy import must not hide a layer break or a cycle.
* No two files import each other, directly or round a longer circle.
* No module imports another module's private (``_underscore``) name.
* No comment or docstring points to a design document outside the repository.

Each rule is also checked against a small made-up tree, so that the checker itself is
known to find what it looks for.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("stimuli", "experiment", "analysis")
#: A package may import the packages at its own rank or below.
RANK = {"stimuli": 0, "experiment": 1, "analysis": 2}


def module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def project_modules(root: Path) -> dict[str, Path]:
    return {module_name(root, p): p for pkg in PACKAGES if (root / pkg).is_dir()
            for p in sorted((root / pkg).rglob("*.py"))}


def imports_of(name: str, path: Path, modules: dict[str, Path]):
    """``(imported module, imported names, line)`` for every project import of one file.

    ``from pkg import sub`` counts as an import of the module ``pkg.sub`` when that is
    a module; relative imports are resolved against the file's package.
    """
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] in PACKAGES:
                    out.append((a.name, (), node.lineno))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] not in PACKAGES:
                continue
            names = tuple(a.name for a in node.names)
            plain = [n for n in names if f"{target}.{n}" not in modules]
            for n in names:
                if f"{target}.{n}" in modules:
                    out.append((f"{target}.{n}", (), node.lineno))
            if plain or not names:
                out.append((target, tuple(plain), node.lineno))
    return out


def owner(target: str, modules: dict[str, Path]) -> str | None:
    """The project module a dotted import name refers to (the longest existing prefix)."""
    parts = target.split(".")
    for k in range(len(parts), 0, -1):
        cand = ".".join(parts[:k])
        if cand in modules:
            return cand
    return None


def import_graph(root: Path):
    modules = project_modules(root)
    edges: dict[str, set[str]] = {m: set() for m in modules}
    found = []
    for name, path in modules.items():
        for target, names, line in imports_of(name, path, modules):
            mod = owner(target, modules)
            found.append((name, path, target, mod, names, line))
            if mod and mod != name:
                edges[name].add(mod)
    return modules, edges, found


def layer_violations(root: Path) -> list[str]:
    _, _, found = import_graph(root)
    bad = []
    for name, path, target, _, _, line in found:
        src, dst = name.split(".")[0], target.split(".")[0]
        if RANK[dst] > RANK[src]:
            bad.append(f"{path.relative_to(root)}:{line}: {src} (layer {RANK[src]}) imports {target} "
                       f"(layer {RANK[dst]})")
    return bad


def cycles(root: Path) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    _, edges, _ = import_graph(root)
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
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
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def private_imports(root: Path) -> list[str]:
    _, _, found = import_graph(root)
    bad = []
    for name, path, target, mod, names, line in found:
        for n in names:
            if n.startswith("_") and not n.startswith("__"):
                bad.append(f"{path.relative_to(root)}:{line}: imports private {target}.{n}")
        last = target.split(".")[-1]
        if last.startswith("_") and not last.startswith("__"):
            bad.append(f"{path.relative_to(root)}:{line}: imports private module {target}")
    return bad


# ----------------------------------------------------------------------------- the real tree


def test_layers_point_one_way():
    assert layer_violations(ROOT) == []


def test_no_import_cycles():
    assert cycles(ROOT) == []


def test_no_private_name_crosses_a_module():
    assert private_imports(ROOT) == []


def test_no_reference_to_a_design_document_outside_the_repository():
    hits = []
    for p in [*ROOT.glob("*.md"), *ROOT.glob("docs/*.md"), *ROOT.glob("config/*.toml"), ROOT / "Makefile",
              *[q for pkg in (*PACKAGES, "tests", "bench") for q in (ROOT / pkg).rglob("*.py")]]:
        if p == Path(__file__).resolve():
            continue
        for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
            if "DESIGN.md" in line or "../shared/DESIGN" in line:
                hits.append(f"{p.relative_to(ROOT)}:{i}")
    assert hits == []


def test_every_architecture_reference_names_a_section_that_exists():
    """``docs/architecture.md, "Section"`` in a comment must name one of its headings."""
    import re
    doc = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    headings = {h.strip() for h in re.findall(r"^#+ (.+)$", doc, flags=re.M)}
    missing = []
    for pkg in (*PACKAGES, "tests", "bench"):
        for p in (ROOT / pkg).rglob("*.py"):
            if p == Path(__file__).resolve():
                continue
            for m in re.finditer(r'architecture\.md,\s*"([^"]+)"', p.read_text(encoding="utf-8")):
                if " ".join(m.group(1).split()) not in headings:
                    missing.append(f"{p.relative_to(ROOT)}: {m.group(1)!r}")
    assert missing == [], f"headings: {sorted(headings)}"


def _layout_rows(text: str, heading: str) -> dict[str, str]:
    """``folder/ -> row text`` of the first table under ``heading``."""
    import re
    section = text.split(heading, 1)[1]
    rows = {}
    for line in section.splitlines():
        m = re.match(r"^\| `([a-z_/]+/)`(?:, [^|]*)? \|(.*)\|$", line)
        if m:
            rows[m.group(1)] = line
        elif rows and not line.startswith("|"):
            break
    return rows


def test_the_design_document_lists_every_module():
    """docs/architecture.md, "Packages": each module and subpackage of a folder is named in its row."""
    rows = _layout_rows((ROOT / "docs" / "architecture.md").read_text(encoding="utf-8"), "## Packages")
    missing = []
    for folder, row in rows.items():
        d = ROOT / folder
        if folder.split("/")[0] not in PACKAGES or not d.is_dir():
            continue
        for p in sorted(d.iterdir()):
            name = p.stem if p.suffix == ".py" else p.name
            if p.name == "__init__.py" or p.name.startswith((".", "__")) or (p.is_file() and p.suffix != ".py"):
                continue
            if p.is_dir() and f"{folder}{p.name}/" in rows:
                continue                                   # a subpackage with a row of its own
            if f"`{name}`" not in row and f"`{name}/`" not in row:
                missing.append(f"{folder}{p.name}")
    assert rows and missing == []


def test_the_readme_layout_table_names_every_folder_and_module():
    """Every subpackage is named, and every module of a folder that has a row of its own."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    table = text.split("## Project layout", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in table.splitlines():
        if line.startswith("| `"):
            for cell in line.split("|")[1].split(","):
                cell = cell.strip().strip("`")
                folder = cell if cell.endswith("/") else cell.rpartition("/")[0] + "/"
                rows.setdefault(folder, "")
                rows[folder] += line
    missing = []
    for pkg in PACKAGES:
        for p in sorted((ROOT / pkg).rglob("*")):
            rel = p.relative_to(ROOT).as_posix()
            if "__pycache__" in rel or p.name == "__init__.py" or p.name.startswith("."):
                continue
            if p.is_dir() and (p / "__init__.py").exists():
                if f"`{rel}/`" not in table and f"`{p.name}/`" not in table:
                    missing.append(f"{rel}/")
            elif p.suffix == ".py":
                folder = rel.rpartition("/")[0] + "/"
                if folder in rows and f"`{p.name}`" not in rows[folder] and f"`{rel}`" not in rows[folder]:
                    missing.append(rel)
    assert rows and missing == []


# ----------------------------------------------------------------------------- the checker itself


def _tree(tmp_path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir(exist_ok=True)
        (tmp_path / pkg / "__init__.py").touch()
    return tmp_path


def test_checker_finds_a_lazy_upward_import(tmp_path):
    root = _tree(tmp_path, {"stimuli/a.py": "def f():\n    from analysis import b\n",
                            "analysis/b.py": "", "experiment/c.py": "import stimuli.a\n"})
    bad = layer_violations(root)
    assert len(bad) == 1 and "stimuli/a.py:2" in bad[0] and "analysis.b" in bad[0]


def test_checker_finds_a_cycle_through_relative_and_lazy_imports(tmp_path):
    root = _tree(tmp_path, {"stimuli/x/__init__.py": "", "stimuli/x/a.py": "from .b import g\n",
                            "stimuli/x/b.py": "def g():\n    from stimuli.x import c\n",
                            "stimuli/x/c.py": "from . import a\n", "stimuli/d.py": "from stimuli.x import a\n"})
    assert cycles(root) == [["stimuli.x.a", "stimuli.x.b", "stimuli.x.c"]]


def test_checker_finds_a_cycle_with_a_package_init(tmp_path):
    """A package that imports its submodule, which imports names back from the package."""
    root = _tree(tmp_path, {"stimuli/r/__init__.py": "def f():\n    from stimuli.r import u\nX = 1\n",
                            "stimuli/r/u.py": "from stimuli.r import X\n"})
    assert cycles(root) == [["stimuli.r", "stimuli.r.u"]]


def test_checker_finds_private_names(tmp_path):
    root = _tree(tmp_path, {"stimuli/a.py": "_hidden = 1\n", "stimuli/b.py": "from stimuli.a import _hidden\n",
                            "stimuli/c.py": "from stimuli import _private_mod\n", "stimuli/_private_mod.py": ""})
    bad = private_imports(root)
    assert len(bad) == 2 and any("_hidden" in b for b in bad) and any("_private_mod" in b for b in bad)


@pytest.mark.parametrize("text", ["from stimuli import a\n", "import stimuli.a\n", "from . import a\n"])
def test_checker_accepts_clean_imports(tmp_path, text):
    root = _tree(tmp_path, {"stimuli/a.py": "", "stimuli/b.py": text, "analysis/z.py": "from stimuli import b\n"})
    assert layer_violations(root) == [] and cycles(root) == [] and private_imports(root) == []
