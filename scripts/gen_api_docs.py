"""Generate docs/api.md from the docstrings of ddpkit's public names.

    python scripts/gen_api_docs.py            # (re)write docs/api.md
    python scripts/gen_api_docs.py --check    # exit 1 if docs/api.md differs from the code

The public names are ``ddpkit.__all__`` (modules excepted), the ``__all__`` of
``ddpkit.costs``, ``ddpkit.solvers``, ``ddpkit.problems`` and ``ddpkit.control``, and the
public classes and functions of ``ddpkit.plot`` and ``ddpkit.viz``. Each is documented
once, under the module that defines it, in source order: its signature, its docstring,
and for a class the first docstring paragraph of each public method or property it
defines (or inherits from a private base). The output depends only on the code:
tests/test_docs.py checks that docs/api.md equals it.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUTPUT = ROOT / "docs" / "api.md"

#: Where the public names come from, in the order their access paths are preferred.
SOURCES = ("ddpkit", "ddpkit.costs", "ddpkit.multibody", "ddpkit.solvers", "ddpkit.problems",
           "ddpkit.control", "ddpkit.plot", "ddpkit.viz")

#: The sections, the library's layers bottom up: a name is listed under the module that
#: defines it, or under the package for the modules of these packages.
SECTIONS = ("ddpkit.stack", "ddpkit.state", "ddpkit.policy", "ddpkit.action", "ddpkit.analytic",
            "ddpkit.multibody.kinematics", "ddpkit.multibody.actuation",
            "ddpkit.multibody.free_fwd", "ddpkit.multibody.contacts",
            "ddpkit.multibody.contact_fwd", "ddpkit.multibody.impulse",
            "ddpkit.multibody.integrators", "ddpkit.costs.residual",
            "ddpkit.costs.frames", "ddpkit.costs.activation", "ddpkit.costs.cost_sum",
            "ddpkit.costs.contact", "ddpkit.constraints",
            "ddpkit.problem", "ddpkit.solvers", "ddpkit.problems", "ddpkit.control",
            "ddpkit.plot", "ddpkit.viz")
PACKAGES = ("ddpkit.analytic", "ddpkit.solvers", "ddpkit.problems", "ddpkit.control")

_ROLE = re.compile(r":(?:class|meth|func|attr|data|mod|obj|exc):`(~?)([^`]+)`")
_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")


def _public_names(module) -> list[str]:
    """``module.__all__``, or its public classes and functions defined in it."""
    if hasattr(module, "__all__"):
        return list(module.__all__)
    return [name for name, obj in vars(module).items()
            if not name.startswith("_") and (inspect.isclass(obj) or inspect.isfunction(obj))
            and getattr(obj, "__module__", None) == module.__name__]


def section_of(module_name: str) -> str:
    """The section of a defining module: its package for the modules of PACKAGES."""
    for package in PACKAGES:
        if module_name.startswith(package + "."):
            return package
    return module_name


def collect() -> dict[str, list[tuple[str, object]]]:
    """{section: [(access path, object)]}, each object once (first path wins), in source
    order."""
    seen: set[int] = set()
    sections: dict[str, list[tuple[str, object]]] = {}
    for source in SOURCES:
        module = importlib.import_module(source)
        for name in _public_names(module):
            obj = getattr(module, name)
            obj = getattr(obj, "py_func", obj)  # a numba kernel: its Python function
            if not (inspect.isclass(obj) or inspect.isfunction(obj)) or id(obj) in seen:
                continue
            seen.add(id(obj))
            sections.setdefault(section_of(obj.__module__), []).append(
                (f"{source}.{name}", obj))
    for entries in sections.values():
        entries.sort(key=lambda entry: (entry[1].__module__, _line(entry[1])))
    order = {name: i for i, name in enumerate(SECTIONS)}
    return dict(sorted(sections.items(), key=lambda item: (order.get(item[0], len(order)),
                                                           item[0])))


def _line(obj) -> int:
    try:
        return inspect.getsourcelines(obj)[1]
    except (OSError, TypeError):
        return 0


# -- formatting -----------------------------------------------------------------------------

def _annotation(annotation) -> str:
    if isinstance(annotation, str):  # postponed evaluation: the source text
        return annotation
    return inspect.formatannotation(annotation)


def _default(value) -> str:
    if inspect.isclass(value) or inspect.isfunction(value):
        return value.__name__
    return _ADDRESS.sub("", repr(value))


def signature(obj, drop_first: bool = False, returns: bool = True) -> str:
    """``(a: int, b=1, *, c: str = 'x') -> T`` from inspect, annotations as written."""
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return "(...)"
    params = list(sig.parameters.values())
    if drop_first and params and params[0].name in ("self", "cls"):
        params = params[1:]
    parts: list[str] = []
    star = False
    for i, p in enumerate(params):
        if p.kind is p.KEYWORD_ONLY and not star:
            parts.append("*")
            star = True
        text = p.name
        if p.kind is p.VAR_POSITIONAL:
            text, star = "*" + p.name, True
        elif p.kind is p.VAR_KEYWORD:
            text = "**" + p.name
        if p.annotation is not p.empty:
            text += ": " + _annotation(p.annotation)
        if p.default is not p.empty:
            text += (" = " if p.annotation is not p.empty else "=") + _default(p.default)
        parts.append(text)
        last_positional_only = (p.kind is p.POSITIONAL_ONLY
                                and (i + 1 == len(params)
                                     or params[i + 1].kind is not p.POSITIONAL_ONLY))
        if last_positional_only:
            parts.append("/")
    text = "(" + ", ".join(parts) + ")"
    if returns and sig.return_annotation is not sig.empty:
        text += " -> " + _annotation(sig.return_annotation)
    return text


def markdown(doc: str) -> str:
    """A docstring as markdown: Sphinx roles and ``literals`` as code spans, numpy-style
    section underlines as bold titles, ``::`` literal markers as colons."""
    doc = _ROLE.sub(lambda m: "`" + (m.group(2).split(".")[-1] if m.group(1) else m.group(2))
                    + "`", doc)
    doc = re.sub(r"``([^`]+)``", r"`\1`", doc)
    out: list[str] = []
    in_section = False  # inside a numpy-style section: "name: text" lines become items
    for line in doc.split("\n"):
        if re.fullmatch(r"-{3,}", line.strip()) and out and out[-1].strip():
            out[-1] = f"**{out[-1].strip()}**"
            out.append("")
            in_section = True
            continue
        if not line.strip():
            in_section = False
        elif in_section and re.match(r"[A-Za-z_][\w, *]*:", line):
            line = "- " + line
        elif in_section and line.startswith(" "):
            line = "  " + line.strip()
        if line.rstrip().endswith("::"):
            line = line.rstrip()[:-1]
        out.append(line)
    return "\n".join(out).strip()


def first_paragraph(doc: str | None) -> str:
    if not doc:
        return ""
    paragraph = doc.strip().split("\n\n")[0]
    return " ".join(line.strip() for line in paragraph.split("\n"))


def _members(cls, documented: set[int]) -> list[tuple[str, object, str]]:
    """(name, raw member, kind) of the public methods and properties that ``cls`` defines
    or inherits from bases that are not documented themselves (private helpers)."""
    owners = [cls] + [base for base in cls.__mro__[1:]
                      if base is not object and id(base) not in documented
                      and base.__module__.startswith("ddpkit")]
    members, names = [], set()
    for owner in owners:
        if owner is not cls and not owner.__name__.startswith("_"):
            continue  # a public but undocumented base stops the walk up
        for name, member in vars(owner).items():
            if name.startswith("_") or name in names:
                continue
            if isinstance(member, property):
                kind = "property"
            elif isinstance(member, staticmethod):
                kind, member = "staticmethod", member.__func__
            elif isinstance(member, classmethod):
                kind, member = "classmethod", member.__func__
            elif inspect.isfunction(member):
                kind = "method"
            else:
                continue
            names.add(name)
            members.append((name, member, kind))
    return members


def _bases(cls, paths: dict[int, str]) -> str:
    """The public bases of ``cls``: a private base is replaced by its own bases."""
    names: list[str] = []

    def add(base) -> None:
        if base is object:
            return
        if base.__name__.startswith("_"):
            for b in base.__bases__:
                add(b)
        elif paths.get(id(base), base.__name__) not in names:
            names.append(paths.get(id(base), base.__name__))

    for base in cls.__bases__:
        add(base)
    return ", ".join(f"`{name}`" for name in names)


def render() -> str:
    """The whole of docs/api.md."""
    sections = collect()
    paths = {id(obj): path for entries in sections.values() for path, obj in entries}
    documented = set(paths)
    out = ["# API reference", "",
           "Generated by `scripts/gen_api_docs.py` from the docstrings; do not edit by hand "
           "(`python scripts/gen_api_docs.py` rewrites it, tests/test_docs.py checks it). "
           "Each name is listed under the module that defines it, with the path to import "
           "it by. `ddpkit.viz` is imported on its own (`import ddpkit.viz`).", ""]
    for module_name, entries in sections.items():
        anchor = module_name.replace(".", "")
        names = ", ".join(path.split(".")[-1] for path, _ in entries)
        out.append(f"- [`{module_name}`](#{anchor}): {names}")
    out.append("")
    for module_name, entries in sections.items():
        module = importlib.import_module(module_name)
        out += [f"## {module_name}", ""]
        intro = first_paragraph(inspect.getdoc(module))
        if intro:
            out += [markdown(intro), ""]
        for path, obj in entries:
            out += [f"### `{path}`", ""]
            if inspect.isclass(obj):
                out += ["```", f"class {obj.__name__}{signature(obj, returns=False)}", "```", ""]
                bases = _bases(obj, paths)
                if bases:
                    out += [f"Bases: {bases}", ""]
            else:
                out += ["```", f"{obj.__name__}{signature(obj)}", "```", ""]
            doc = inspect.getdoc(obj)
            if doc:
                out += [markdown(doc), ""]
            if inspect.isclass(obj):
                rows = []
                for name, member, kind in _members(obj, documented):
                    if kind == "property":
                        head = f"`{name}` (property)"
                        doc = member.__doc__
                    else:
                        prefix = "" if kind == "method" else f"{kind} "
                        head = f"{prefix}`{name}{signature(member, drop_first=True)}`"
                        doc = inspect.getdoc(getattr(obj, name))
                    text = first_paragraph(doc)
                    rows.append(f"- {head}" + (f": {markdown(text)}" if text else ""))
                if rows:
                    out += ["Methods and properties:", ""] + rows + [""]
    return "\n".join(out).rstrip() + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="exit 1 if docs/api.md differs from the generated text")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = OUTPUT.read_text(encoding="utf-8") if OUTPUT.exists() else ""
        if current != text:
            print(f"{OUTPUT.relative_to(ROOT)} is stale: run python scripts/gen_api_docs.py")
            return 1
        return 0
    OUTPUT.parent.mkdir(parents=True, exist_ok=True)
    OUTPUT.write_text(text, encoding="utf-8")
    print(f"wrote {OUTPUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
