"""Sphinx configuration of the API reference (autodoc + napoleon, Google-style docstrings).

Build (what CI runs; nitpicky, every warning an error, so a stale ``:func:`` fails)::

    python3 -m pip install '.[docs]'
    python3 -m sphinx -W -n --keep-going -b html docs/api /tmp/gtsam_handeye_api

The package is imported from this source tree. Each module is documented once, on its stage's page
(the build fails when a module of the package is on no page). The public names of a package with an
``__all__`` (``gtsam_handeye.calibrate``, ``gtsam_handeye.files.read_poses``, ...) are a table made from
that ``__all__`` (``.. public-names::``), and each is an alias of its definition, so either name
resolves. A docstring's short name resolves as Python would resolve it there: what the module imports
under that name, or what the class inherits. Only external names (gtsam, numpy, the standard library,
the builtins) are exempt from the nitpicky check: intersphinx needs the network, which CI does not have.
"""

from __future__ import annotations

import importlib
import inspect
import itertools
import pkgutil
import re
import sys
from pathlib import Path
from typing import Any

from sphinx.util.docutils import SphinxDirective

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE.parents[1]))

import gtsam_handeye  # noqa: E402  (after the path is set)

project = "gtsam_handeye"
author = "gtsam_handeye authors"
release = gtsam_handeye.__version__
version = release

extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon"]
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
# A class's "Attributes:" become fields of the class; autodoc documents each attribute itself (from its
# annotation), so an attribute has one target.
napoleon_use_ivar = True
# Sections of the package's own besides Google's, in the "Args:" style ("key: description").
napoleon_custom_sections = [("Noise models", "params_style")]

# Every module's public names, whether or not in its ``__all__`` (docstrings refer to its constants);
# imported names are left to their own module. A module constant is documented when it has a ``#:``
# comment (autodoc documents no bare constant).
autodoc_default_options = {"members": True, "undoc-members": True, "show-inheritance": True,
                           "ignore-module-all": True}
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_preserve_defaults = True

html_theme = "alabaster"
exclude_patterns = ["_build"]

# External names only (no network for intersphinx): the third-party packages the signatures use, the
# standard library's modules and the builtins. Never a gtsam_handeye name.
_EXTERNAL = ["gtsam", "numpy", "np", "npt", "matplotlib", "yaml", "cv2", "scipy", "threadpoolctl"]
_STDLIB = ["collections", "pathlib", "argparse", "abc", "contextlib", "typing", "types", "os", "io", "enum"]
_BUILTINS = ["dict", "list", "tuple", "set", "frozenset", "int", "float", "complex", "str", "bytes", "bool",
             "object", "type", "None", "Ellipsis", "slice", "range", "ValueError", "TypeError", "KeyError",
             "IndexError", "RuntimeError", "OSError", "FileNotFoundError", "Exception", "NotImplementedError"]
nitpick_ignore_regex = [
    (r"py:.*", rf"({'|'.join(_EXTERNAL + _STDLIB)})(\..*)?"),
    (r"py:.*", rf"({'|'.join(_BUILTINS)}|NDArray|ndarray|ArrayLike|DTypeLike)"),
]

#: The packages whose ``__all__`` is public API (a ``public-names`` table on their page).
_PACKAGES_WITH_TABLES = ("gtsam_handeye", "gtsam_handeye.files", "gtsam_handeye.paper.methods")


def _walked_modules() -> set[str]:
    """Every module and subpackage of gtsam_handeye (importing them)."""
    walked = pkgutil.walk_packages(gtsam_handeye.__path__, prefix="gtsam_handeye.")
    return {"gtsam_handeye"} | {info.name for info in walked}


def _check_pages(app: Any) -> None:
    """Warn (an error under ``-W``) for a module on no page, or a page naming no module."""
    from sphinx.util import logging

    logger = logging.getLogger(__name__)
    text = "\n".join(page.read_text(encoding="utf-8") for page in sorted(_HERE.glob("*.rst")))
    documented = set(re.findall(r"^\.\. automodule:: (\S+)", text, re.MULTILINE))
    walked = _walked_modules()
    for name in sorted(walked - documented):
        logger.warning("module %s is on no page of docs/api: add an automodule directive for it", name)
    for name in sorted(documented - walked):
        logger.warning("docs/api documents %s, which is no module of the package", name)


def _definition(package_name: str, name: str) -> str | None:
    """The documented full name of the object a package re-exports as ``name`` (None: defined there)."""
    value = getattr(importlib.import_module(package_name), name)
    owner = getattr(value, "__module__", None)
    if isinstance(owner, str) and owner != package_name and hasattr(value, "__qualname__"):
        return f"{owner}.{value.__qualname__}"
    for module_name, module in sorted(sys.modules.items()):
        if module_name.startswith(package_name + ".") and getattr(module, name, None) is value:
            return f"{module_name}.{name}"
    return None


def _alias_public_names(app: Any, env: Any) -> None:
    """Register each package's public name (and its members) as an alias of the module's definition."""
    objects = env.get_domain("py").objects
    for package_name in _PACKAGES_WITH_TABLES:
        for name in importlib.import_module(package_name).__all__:
            definition = _definition(package_name, name)
            if definition is None or definition not in objects:
                continue
            public = f"{package_name}.{name}"
            for full, entry in list(objects.items()):
                if full == definition or full.startswith(definition + "."):
                    objects.setdefault(public + full[len(definition):], entry._replace(aliased=True))


_INLINE_LITERAL = re.compile(r"(``.+?``)")


def _escape_bars(lines: list[str]) -> None:
    """Escape ``|`` outside literals: the docstrings write norms as ``|t|``, not reST substitutions."""
    literal_indent: int | None = None
    for i, line in enumerate(lines):
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if literal_indent is not None and (not stripped or indent > literal_indent):
            continue
        literal_indent = indent if stripped.endswith("::") else None
        if "|" in line and not stripped.startswith((">>>", "...")):
            parts = _INLINE_LITERAL.split(line)
            lines[i] = "".join(p if k % 2 else p.replace("|", "\\|") for k, p in enumerate(parts))


def _summary(package_name: str, name: str) -> str:
    """The first paragraph of a public name's docstring, its roles as literals (one line of reST)."""
    from sphinx.pycode import ModuleAnalyzer

    value = getattr(importlib.import_module(package_name), name)
    definition = _definition(package_name, name) or f"{package_name}.{name}"
    module_name, _, attribute = definition.rpartition(".")
    attribute_docs = ModuleAnalyzer.for_module(module_name).find_attr_docs()
    if ("", attribute) in attribute_docs:
        lines = list(attribute_docs[("", attribute)])
    else:
        lines = (inspect.getdoc(value) or "").splitlines()
    paragraph = " ".join(line.strip() for line in itertools.takewhile(str.strip, lines))
    paragraph = re.sub(r":[a-z:]+:`~?\.?([^`<]*?)(?: <[^>]*>)?`", lambda m: f"``{m.group(1).split('.')[-1]}``",
                       paragraph)
    escaped = [paragraph]
    _escape_bars(escaped)
    return escaped[0]


class _PublicNames(SphinxDirective):
    """``.. public-names:: package``: a table of the package's ``__all__``, linked to the definitions."""

    required_arguments = 1

    def run(self) -> list[Any]:
        package_name = self.arguments[0]
        names = [n for n in importlib.import_module(package_name).__all__ if n != "__version__"]
        rows = [".. list-table::", "   :widths: 30 70", ""]
        for name in sorted(names, key=str.lower):
            target = _definition(package_name, name) or f"{package_name}.{name}"
            rows += [f"   * - :py:obj:`{name} <{target}>`", f"     - {_summary(package_name, name)}"]
        return self.parse_text_to_nodes("\n".join(rows))


def _docstring(app: Any, what: str, name: str, obj: object, options: Any, lines: list[str]) -> None:
    """Napoleon on the docstring, after two adaptations to how the package writes its docstrings.

    Bars are escaped (:func:`_escape_bars`), and an attribute's first line is prose, not napoleon's
    ``type: description`` ("The format of each extension: ..."): the types come from the annotations.
    """
    from sphinx.ext import napoleon

    _escape_bars(lines)
    kind = "object" if what in ("attribute", "data", "property") else what
    napoleon._process_docstring(app, kind, name, obj, options, lines)


def _class(module: Any, class_path: str | None) -> type | None:
    """The class ``class_path`` (dotted) of ``module``, or None."""
    klass = module
    for part in (class_path or "").split("."):
        klass = getattr(klass, part, None)
    return klass if isinstance(klass, type) else None


def _listed_attributes(klass: type) -> set[str]:
    """The names a class's docstring lists under "Attributes:" (napoleon renders them inside the class)."""
    doc = inspect.getdoc(klass) or ""
    section = re.search(r"^Attributes:\n((?:(?: {4}.*)?\n?)+)", doc, re.MULTILINE)
    return set(re.findall(r"^ {4}(\w+)\b[^:\n]*:", section.group(1), re.MULTILINE)) if section else set()


def _class_member(klass: type, name: str) -> tuple[str, str] | None:
    """``klass.name`` as Python finds it: (full name, its role) in the first class of the MRO defining it.

    An attribute only listed under a class's "Attributes:" resolves to that class, where it is described.
    """
    for base in klass.__mro__:
        if name in vars(base) or name in getattr(base, "__annotations__", {}):
            return f"{base.__module__}.{base.__qualname__}.{name}", ""
        if name in _listed_attributes(base):
            return f"{base.__module__}.{base.__qualname__}", "class"
    return None


def _named(module: Any, target: str) -> list[tuple[str, str]]:
    """The full names ``target`` may stand for in ``module``'s namespace (a name it defines or imports)."""
    head, _, rest = target.partition(".")
    if not hasattr(module, head):
        return []
    value = getattr(module, head)
    suffix = f".{rest}" if rest else ""
    owner, qualname = getattr(value, "__module__", None), getattr(value, "__qualname__", None)
    if inspect.ismodule(value):
        return [(value.__name__ + suffix, "")]
    if isinstance(value, type) and rest and "." not in rest:
        member = _class_member(value, rest)
        return [member] if member else []
    if isinstance(owner, str) and isinstance(qualname, str):
        return [(f"{owner}.{qualname}{suffix}", "")]
    return [(f"{name}.{head}{suffix}", "") for name, m in sorted(sys.modules.items())  # a constant
            if name.startswith("gtsam_handeye") and getattr(m, head, None) is value]


def _in_namespace(module_name: str, class_path: str | None, target: str,
                  objects: dict[str, Any]) -> tuple[str, str] | None:
    """The documented full name of ``target`` (and the role to resolve it by; "" keeps the reference's)
    as Python resolves it where the docstring is.

    In a docstring of module M, ``ToolError`` is M's ``ToolError``, which M may import; in a docstring of
    a class, ``optimize`` is the class's method, which it may inherit, and an inherited docstring's names
    are those of the module it was written in. None when there is no such name or its object is
    documented nowhere.
    """
    module = sys.modules.get(module_name)
    if module is None:
        return None
    klass = _class(module, class_path) if class_path else None
    candidates = []
    if klass is not None and "." not in target:
        candidates.append(_class_member(klass, target))
    modules = [module] + ([sys.modules[b.__module__] for b in klass.__mro__[1:]] if klass is not None else [])
    for namespace in modules:
        candidates += _named(namespace, target)
    return next((c for c in candidates if c and c[0] in objects and not objects[c[0]].aliased), None)


def _resolve_imported(app: Any, env: Any, node: Any, contnode: Any) -> Any:
    """Resolve a reference the Python domain missed as Python would (:func:`_in_namespace`)."""
    if node.get("refdomain") != "py" or not node.get("py:module"):
        return None
    domain = env.get_domain("py")
    found = _in_namespace(node["py:module"], node.get("py:class"), node["reftarget"].lstrip("."), domain.objects)
    if found is None:
        return None
    full, role = found
    return domain.resolve_xref(env, node["refdoc"], app.builder, role or node["reftype"], full, node, contnode)


def _public_signature(obj: object) -> str | None:
    """``obj``'s signature without its private (``_``-prefixed) parameters; None when it has none."""
    from sphinx.util.inspect import signature, stringify_signature

    function = obj.__init__ if isinstance(obj, type) else obj  # type: ignore[misc]
    try:
        full = signature(function, bound_method=isinstance(obj, type))
    except (TypeError, ValueError):
        return None
    public = [p for p in full.parameters.values() if not p.name.startswith("_")]
    if len(public) == len(full.parameters):
        return None
    return stringify_signature(full.replace(parameters=public), show_return_annotation=False,
                               unqualified_typehints=True)


def _signature(app: Any, what: str, name: str, obj: object, options: Any, signature: str | None,
               return_annotation: str | None) -> tuple[str | None, str | None] | None:
    """Shown signatures: no private parameter (a dataclass's internal state), and a field's default
    factory as ``...`` (``<factory>`` is no Python expression for the signature parser)."""
    if signature is None:
        return None
    if "(_" in signature or ", _" in signature:
        signature = _public_signature(obj) or signature
    return signature.replace("<factory>", "..."), return_annotation


def setup(app: Any) -> None:
    """Register the pages' checks, the public names' aliases and the docstrings' processing."""
    from sphinx.ext import napoleon

    for listener in list(app.events.listeners["autodoc-process-docstring"]):
        if listener.handler is napoleon._process_docstring:
            app.disconnect(listener.id)
    app.connect("autodoc-process-docstring", _docstring)
    app.connect("autodoc-process-signature", _signature)
    app.add_directive("public-names", _PublicNames)
    app.connect("builder-inited", _check_pages)
    app.connect("env-updated", _alias_public_names)
    app.connect("missing-reference", _resolve_imported)
