"""Writes ``_methods.py``, the method classes, from the Rust registry (``ephe::methods``).

``python -m ephe._generate crates/ephe-py/python/ephe/_methods.py`` rewrites the source
file (run it after adding a method or a setting to the Rust library, with the package
rebuilt); ``--check`` exits 1 instead when the file is out of date; without a path, the
installed copy is meant. The tests check that the installed file is what the installed
library's registry gives. Each class's signature, types, docstring and
defaults come from the registry, so the Python classes cannot disagree with the library.
"""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path
from typing import Any

from . import _ephe

#: Methods with a hand-written class (Restarts takes another optimizer as its base).
HAND_WRITTEN = frozenset({"restarts"})

_HEADER = '''"""The method classes, generated from the Rust registry (``ephe::methods``) by
``python -m ephe._generate``. Do not edit: a test fails when this file and the registry
disagree. Each class builds the state of its method from keyword settings named as in the
TOML files; ``None`` leaves a setting at the library's default, which each docstring gives.
"""

from __future__ import annotations

from typing import Any, Literal

from ._optimizers import Optimizer'''


def _clean(doc: str) -> str:
    """A registry doc (plain text already: the registry turns intra-doc links into names)
    as a docstring's text: crate paths named as ``ephe::``, backslashes escaped."""
    return doc.replace("crate::", "ephe::").replace("\\", "\\\\")


def _python_value(value: Any) -> str:
    """A default as Python writes it."""
    if value is None:
        return "None"
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


def _annotation(setting: dict[str, Any]) -> str:
    """The Python type of a setting, from its kind."""
    kind: str = setting["kind"]
    if kind.startswith("one of "):
        names = ", ".join(f'"{n}"' for n in kind[len("one of ") :].split(", "))
        base = f"Literal[{names}]"
    else:
        base = {"integer": "int", "number": "float", "boolean": "bool"}.get(kind, "Any")
    if setting["required"] or base == "Any":
        return base
    return f"{base} | None"


def _wrap(text: str, indent: int, hanging: int = 4) -> list[str]:
    """Lines of at most 100 characters, the first at ``indent``, the rest ``hanging`` more."""
    lead = " " * indent
    return textwrap.wrap(
        text,
        width=100,
        initial_indent=lead,
        subsequent_indent=lead + " " * hanging,
        break_on_hyphens=False,
        break_long_words=False,
    )


def _init_source(cls: str, settings: list[dict[str, Any]]) -> list[str]:
    """The ``__init__`` of a class taking these settings (``cls`` names it in its doc)."""
    required = [s for s in settings if s["required"]]
    optional = [s for s in settings if not s["required"]]
    out = ["    def __init__(", "        self,"]
    out += [f"        {s['key']}: {_annotation(s)}," for s in required]
    out.append("        *,")
    out += [f"        {s['key']}: {_annotation(s)} = None," for s in optional]
    out += ["        episode_seed: int = 0,", "    ) -> None:"]
    out.append(f'        """Builds {cls}; None leaves a setting at its default.')
    out += ["", "        Args:"]
    for s in settings:
        text = _clean(s["doc"])
        if not s["required"]:
            text += f" Default: {_python_value(s['default'])}."
        out += _wrap(f"{s['key']}: {text}", 12)
    out += _wrap("episode_seed: root of the candidates' episode seeds (default 0).", 12)
    out += ['        """', "        super().__init__("]
    out += [f"            {s['key']}={s['key']}," for s in settings]
    out += ["            episode_seed=episode_seed,", "        )"]
    return out


def _class_source(method: dict[str, Any], base: str = "Optimizer") -> str:
    """The source of one method's class; with a ``base`` of the same settings, only its
    name, doc and method tag."""
    name, cls = method["name"], method["class"]
    out = [f"class {cls}({base}):"]
    out += _wrap(f'"""{_clean(method["summary"])}"""', 4, 0)
    out += ["", f'    method = "{name}"']
    if base == "Optimizer":
        out += ["", *_init_source(cls, method["settings"])]
    return "\n".join(out)


def _shared_source(base: str, first: dict[str, Any]) -> str:
    """A private base class holding the ``__init__`` of methods that share one config."""
    out = [f"class {base}(Optimizer):"]
    out += [f'    """The settings of {first["class"]} and the methods that share its config."""']
    out += ["", *_init_source("the optimizer", first["settings"])]
    return "\n".join(out)


def source() -> str:
    """The text ``_methods.py`` must hold for the registry of the installed library."""
    methods = [m for m in _ephe.methods() if m["name"] not in HAND_WRITTEN]
    # Sorted as ruff sorts __all__: the all-capital names first.
    classes = sorted((m["class"] for m in methods), key=lambda c: (not c.isupper(), c))
    names = ", ".join(f'"{c}"' for c in classes)
    head = f"{_HEADER}\n\n__all__ = [{names}]"
    # Methods of one config (EPHE and EPHE with a full covariance) share one __init__,
    # written once in a private base that each of them extends.
    key = [(m["arguments"], m["settings"]) for m in methods]
    blocks = []
    for i, m in enumerate(methods):
        first = key.index(key[i])
        if key.count(key[i]) == 1:
            blocks.append(_class_source(m))
            continue
        base = f"_{methods[first]['class']}Settings"
        if first == i:
            blocks.append(_shared_source(base, m))
        blocks.append(_class_source(m, base))
    return "\n\n\n".join([head, *blocks]) + "\n"


def path() -> Path:
    """The generated file beside this one."""
    return Path(__file__).with_name("_methods.py")


def main(argv: list[str] | None = None) -> int:
    """Rewrites ``_methods.py`` (the path given, else the installed one), or with
    ``--check`` tells whether it is up to date."""
    args = sys.argv[1:] if argv is None else argv
    paths = [a for a in args if not a.startswith("--")]
    target = Path(paths[0]) if paths else path()
    text = source()
    if "--check" in args:
        current = target.read_text(encoding="utf-8") if target.exists() else ""
        if current != text:
            hint = f"run python -m ephe._generate {target}"
            print(f"{target} is out of date: {hint}", file=sys.stderr)
            return 1
        return 0
    target.write_text(text, encoding="utf-8")
    print(f"wrote {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
