"""Every public name has a numpydoc docstring the API reference can be generated from.

The public names are the ``__all__`` of the top level and of each public subpackage. For each public class
(its constructor's parameters documented in the class docstring), function, method and property defined in
``safetyfilter`` (not inherited from the standard library or a third party; no dunder or private names):

- a docstring exists;
- a ``Parameters`` section lists every parameter of the signature (``self``/``cls`` and private ``_name``
  parameters excepted, a private dataclass field is one; no constructor for an enum or a protocol; ``*args`` and
  ``**kwargs`` as ``*args``/``**kwargs`` or ``args``/``kwargs``) and no parameter the signature does not have,
  each entry ``name`` or ``name : type`` (numpydoc; ``name:`` is malformed);
- a function or method that returns something (an annotation other than ``None``, or without an annotation a
  ``return <value>`` in its body) has a ``Returns`` (or ``Yields``) section; a property's docstring says what it
  is (numpydoc: no sections needed), with no ``type: description`` colon in its first line (napoleon would
  read a type there, and the nitpicky build fail on it);
- one whose own body raises (``raise X(...)``, not a bare re-raise, not in a nested function) has a ``Raises``
  section, and each raised class it can resolve is named there, or a base class of it (a ``ValueError``
  entry covers ``ConfigurationError``). ``raise NotImplementedError`` in an ``abc.abstractmethod`` is the
  interface, not behaviour, and is not required.
"""

from __future__ import annotations

import abc
import ast
import builtins
import enum
import importlib
import inspect
import re
import textwrap

import pytest

import safetyfilter

PACKAGES = (
    "safetyfilter",
    "safetyfilter.constraints",
    "safetyfilter.systems",
    "safetyfilter.laws",
    "safetyfilter.backends",
    "safetyfilter.harness",
    "safetyfilter.harness.control",
    "safetyfilter.harness.nominal",
    "safetyfilter.harness.plants",
    "safetyfilter.harness.scenarios",
)

# Genuine exceptions: qualified name -> why the rule does not apply. Keep it short.
ALLOWED: dict[str, str] = {}

SECTION_NAMES = {"Parameters", "Other Parameters", "Returns", "Yields", "Raises", "Warns", "See Also", "Notes",
                 "References", "Examples", "Attributes", "Methods", "Warnings"}
_ENTRY = re.compile(r"(?P<names>\*{0,2}\w+(?:\s*,\s*\*{0,2}\w+)*)(?:\s+:(?:\s+\S.*)?)?")


def sections(doc: str) -> dict[str, list[str]]:
    """The numpydoc sections of a cleaned docstring: title -> its lines (a title underlined with dashes)."""
    lines = doc.splitlines()
    out: dict[str, list[str]] = {}
    current = None
    i = 0
    while i < len(lines):
        title = lines[i].strip()
        if (i + 1 < len(lines) and title in SECTION_NAMES and re.fullmatch(r"-{3,}", lines[i + 1].strip())
                and not lines[i].startswith(" ")):
            current = out.setdefault(title, [])
            i += 2
            continue
        if current is not None:
            current.append(lines[i])
        i += 1
    return out


def entries(section: list[str]) -> tuple[list[str], list[str]]:
    """(the names of a section's entries, its malformed entry lines): an entry is a line without indent."""
    names, bad = [], []
    for line in section:
        if not line.strip() or line.startswith((" ", "\t")):
            continue
        m = _ENTRY.fullmatch(line.rstrip())
        if m is None:
            bad.append(line)
        else:
            names += [n.strip() for n in m.group("names").split(",")]
    return names, bad


def _own_body(func) -> ast.AST | None:
    try:
        source = textwrap.dedent(inspect.getsource(func))
    except (OSError, TypeError):
        return None
    tree = ast.parse(source)
    return tree.body[0] if tree.body and isinstance(tree.body[0], ast.FunctionDef | ast.AsyncFunctionDef) else None


def _walk_own(node: ast.AST):
    """The nodes of a function's body, not those of the functions, lambdas or classes nested in it."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef | ast.Lambda):
            continue
        yield child
        yield from _walk_own(child)


def raised(func, body: ast.AST) -> list[object]:
    """What a function's own body raises: the class where the name resolves, else the expression's text."""
    out = []
    for node in _walk_own(body):
        if not isinstance(node, ast.Raise) or node.exc is None:
            continue
        exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
        out.append(_resolve(func, exc))
    return out


def _resolve(func, expr: ast.AST):
    parts = []
    while isinstance(expr, ast.Attribute):
        parts.append(expr.attr)
        expr = expr.value
    if not isinstance(expr, ast.Name):
        return ast.unparse(expr)
    namespace = getattr(func, "__globals__", {})
    obj = namespace.get(expr.id, getattr(builtins, expr.id, None))
    for attr in reversed(parts):
        obj = getattr(obj, attr, None)
    return obj if inspect.isclass(obj) and issubclass(obj, BaseException) else expr.id


def returns_value(func, body: ast.AST | None) -> bool:
    ann = inspect.signature(func).return_annotation
    if ann is not inspect.Signature.empty:
        return ann not in (None, "None", type(None))
    if body is None:
        return False
    return any(isinstance(n, ast.Return) and n.value is not None
               and not (isinstance(n.value, ast.Constant) and n.value.value is None) for n in _walk_own(body))


def _raises_names(section: list[str]) -> set[str]:
    """The class names a Raises section lists (``ValueError``, ``safetyfilter.StateError``, ``A or B``)."""
    names = set()
    for line in section:
        if line.strip() and not line.startswith((" ", "\t")):
            for name in re.split(r",|\s+or\s+", line):
                names.add(name.strip().strip("`~").rsplit(".", 1)[-1])
    return names


def check_signature(doc: str, sig: inspect.Signature) -> list[str]:
    problems = []
    secs = sections(doc)
    params = [p for p in sig.parameters.values() if p.name not in ("self", "cls") and not p.name.startswith("_")]
    documented, bad = entries(secs.get("Parameters", []) + secs.get("Other Parameters", []))
    problems += [f"malformed Parameters entry {line.strip()!r} (numpydoc: 'name : type')" for line in bad]
    if params and "Parameters" not in secs:
        problems.append("no Parameters section")
    expected = set()
    for p in params:
        star = {p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "")
        expected |= {star + p.name, p.name}
        if star + p.name not in documented and p.name not in documented:
            problems.append(f"parameter {p.name!r} not documented")
    problems += [f"documents {n!r}, not in the signature" for n in documented if n not in expected]
    return problems


def check_function(func, owner: type | None = None) -> list[str]:
    doc = inspect.getdoc(func)
    if not doc:
        return ["no docstring"]
    problems = check_signature(doc, inspect.signature(func))
    secs = sections(doc)
    body = _own_body(func)
    if returns_value(func, body) and "Returns" not in secs and "Yields" not in secs:
        problems.append("returns a value, no Returns section")
    for title in ("Returns", "Yields", "Raises"):
        if title in secs and not any(line.strip() for line in secs[title]):
            problems.append(f"empty {title} section")
    if body is not None:
        exc = raised(func, body)
        if getattr(func, "__isabstractmethod__", False):
            exc = [e for e in exc if e not in (NotImplementedError, "NotImplementedError")]
        problems += check_raises(exc, secs)
    return problems


def check_raises(exc: list, secs: dict[str, list[str]], where: str = "") -> list[str]:
    """A Raises section if anything is raised; each resolved class, or a base of it, named in it."""
    if not exc:
        return []
    if "Raises" not in secs:
        return [f"{where}raises {sorted({getattr(e, '__name__', e) for e in exc})}, no Raises section"]
    names = _raises_names(secs["Raises"])
    return [f"{where}raises {e.__name__}, not in the Raises section ({sorted(names)})" for e in dict.fromkeys(exc)
            if inspect.isclass(e) and not any(c.__name__ in names for c in e.__mro__)]


def _defined_here(obj) -> bool:
    return (getattr(obj, "__module__", None) or "").split(".")[0] == "safetyfilter"


def _constructor_is_ours(cls: type) -> bool:
    for base in cls.__mro__:
        if "__init__" in vars(base) or "__new__" in vars(base):
            return _defined_here(base)
    return False


def check_class(cls: type) -> list[str]:
    doc = inspect.getdoc(cls) if cls.__doc__ else None
    if not doc:
        return ["no docstring"]
    if issubclass(cls, enum.Enum) or getattr(cls, "_is_protocol", False) or not _constructor_is_ours(cls):
        return []  # an enum's members, a protocol's implementations are made elsewhere
    try:
        sig = inspect.signature(cls)
    except (TypeError, ValueError):
        return []
    problems = check_signature(doc, sig)
    init = vars(cls).get("__init__")
    if inspect.isfunction(init) and _defined_here(init):
        body = _own_body(init)
        problems += check_raises(raised(init, body) if body is not None else [], sections(doc), "__init__ ")
    return problems


def public_objects() -> dict[str, object]:
    """Qualified name -> object, each object once (under the first package listing it)."""
    found: dict[str, object] = {}
    seen: set[int] = set()
    for modname in PACKAGES:
        module = importlib.import_module(modname)
        for name in module.__all__:
            obj = getattr(module, name)
            if id(obj) in seen or inspect.ismodule(obj) or not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue
            if not _defined_here(obj):
                continue
            seen.add(id(obj))
            found[f"{modname}.{name}"] = obj
            if inspect.isclass(obj):
                for attr, member in _members(obj):
                    if id(member) not in seen:
                        seen.add(id(member))
                        found[f"{modname}.{name}.{attr}"] = member
    return found


def _members(cls: type):
    """The public methods and properties of a class, its own and those of its bases defined in safetyfilter."""
    names = set()
    for base in cls.__mro__:
        if not _defined_here(base):
            continue
        for attr, member in vars(base).items():
            if attr.startswith("_") or attr in names:
                continue
            names.add(attr)
            if isinstance(member, staticmethod | classmethod):
                member = member.__func__
            if isinstance(member, property) or (inspect.isfunction(member) and _defined_here(member)):
                yield attr, member


OBJECTS = public_objects()


def test_every_package_defines_all():
    for modname in PACKAGES:
        assert isinstance(getattr(importlib.import_module(modname), "__all__", None), list), modname


def test_the_walk_finds_the_public_names():
    # the imported package is this checkout's (installed from it: the same modules as src/safetyfilter)
    from pathlib import Path

    installed = Path(safetyfilter.__file__).parent
    source = Path(__file__).resolve().parent.parent / "src" / "safetyfilter"
    names = lambda root: sorted(str(p.relative_to(root)) for p in root.rglob("*.py"))  # noqa: E731
    assert names(installed) == names(source), "the installed safetyfilter is not this checkout's: pip install ."
    assert "safetyfilter.SafetyFilter.step" in OBJECTS and "safetyfilter.CartesianState.velocity" in OBJECTS
    assert len(OBJECTS) > 200


def test_allow_list_is_current():
    stale = sorted(set(ALLOWED) - set(OBJECTS))
    assert not stale, f"allow-list entries that are no public name: {stale}"
    assert all(reason.strip() for reason in ALLOWED.values())


def check_property(prop: property) -> list[str]:
    """A docstring whose first line says what the property is, not ``type: description`` (napoleon reads a
    colon there, outside literals and roles, as an inline type, which the nitpicky build cannot resolve)."""
    doc = inspect.getdoc(prop)
    if not doc:
        return ["property without a docstring"]
    first = re.sub(r"``.+?``|:\w+(:\w+)?:`.+?`|`.+?`", "", doc.splitlines()[0])
    if re.search(r"(?<!:):(?!:)", first):
        return [f"a colon in the first line of a property's docstring ({doc.splitlines()[0]!r}): napoleon reads "
                "'type: description'"]
    return []


def problems_of(qual: str, obj) -> list[str]:
    if isinstance(obj, property):
        return check_property(obj)
    if inspect.isclass(obj):
        return check_class(obj)
    return check_function(obj)


@pytest.mark.parametrize("qual", sorted(OBJECTS))
def test_docstring(qual):
    if qual in ALLOWED:
        pytest.skip(ALLOWED[qual])
    problems = problems_of(qual, OBJECTS[qual])
    assert not problems, f"{qual}: " + "; ".join(problems)


def test_parser_catches_what_it_should():
    def f(a, b, *args, **kwargs):
        """Doc.

        Parameters
        ----------
        a : int
            The a.
        b:
        c : float
        """
        if a:
            raise ValueError("a")
        return a

    problems = check_function(f)
    assert "malformed Parameters entry 'b:' (numpydoc: 'name : type')" in problems
    assert "parameter 'args' not documented" in problems
    assert "documents 'c', not in the signature" in problems
    assert "returns a value, no Returns section" in problems
    assert "raises ['ValueError'], no Raises section" in problems

    def k(a):
        """Doc.

        Parameters
        ----------
        a : int

        Raises
        ------
        ValueError
            ``a`` is negative.
        """
        if a < 0:
            raise safetyfilter.ConfigurationError("a")  # a ValueError: covered
        if a > 1:
            raise KeyError(a)

    assert check_function(k) == ["raises KeyError, not in the Raises section (['ValueError'])"]

    class Base(abc.ABC):
        @abc.abstractmethod
        def g(self) -> None:
            """Doc."""
            raise NotImplementedError

    assert check_function(Base.g) == []
