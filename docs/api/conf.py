"""Sphinx configuration of the gaavoid-cosim API reference.

Build (warnings are errors, as in CI)::

    sphinx-build -W --keep-going -b html docs/api build/api-html

The pages are generated from the numpydoc docstrings (``sphinx.ext.napoleon``).
Two directives defined here keep the pages in step with the code:

``.. public-api::``
    A table of ``gaavoid_cosim.__all__`` (``gc.run``, ``gc.CoSimulation``, ...),
    each name linked to the module page that documents it.
``.. package-modules:: gaavoid_cosim.core``
    One section per module of a subpackage, found by walking the package, so
    a module added later appears without editing these sources.

References to a re-exported name (``gaavoid_cosim.run``) resolve to the
defining module; a reference into ``gaavoid_cosim`` that names nothing (a
module that moved) is a warning, hence an error in the build.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import sys
from pathlib import Path

from docutils import nodes
from docutils.parsers.rst import directives
from docutils.statemachine import StringList
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))  # a checkout builds without being installed

import gaavoid_cosim  # noqa: E402

logger = logging.getLogger(__name__)

project = "gaavoid-cosim"
author = "the gaavoid-cosim authors"
copyright = f"2026, {author}"
release = gaavoid_cosim.__version__
version = release

extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon"]

root_doc = "index"
exclude_patterns = ["_build"]
html_theme = "alabaster"
html_title = f"gaavoid-cosim {release} API"
html_static_path: list[str] = []

autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_default_options = {"show-inheritance": True}
# Optional dependencies are imported lazily by the package itself; nothing to mock.
autodoc_mock_imports: list[str] = []

napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
napoleon_use_ivar = True  # "Attributes" of dataclasses as fields, not duplicate objects


def _public() -> list[tuple[str, str, str]]:
    """``(name, defining module, one-line summary)`` for every name of ``__all__``."""
    rows = []
    for name in gaavoid_cosim.__all__:
        obj = getattr(gaavoid_cosim, name)
        if isinstance(obj, str):  # __version__
            rows.append((name, "", f"the installed version, ``{obj}``"))
            continue
        doc = inspect.getdoc(obj) or ""
        rows.append((name, obj.__module__, doc.strip().split("\n\n")[0].replace("\n", " ")))
    return rows


class PublicApi(SphinxDirective):
    """A table of ``gaavoid_cosim.__all__``: name, where it is documented, summary.

    Each object is documented once, on the page of the module that defines it;
    references to its public name (``gaavoid_cosim.run``) resolve there too
    (see :func:`_resolve_package_refs`).
    """

    has_content = False

    def run(self) -> list[nodes.Node]:
        lines = [".. list-table::", "   :header-rows: 1", "   :widths: 25 75", ""]
        lines += ["   * - ``gc.`` name", "     - what it is"]
        for name, module, summary in _public():
            ref = f":py:obj:`{name} <{module}.{name}>`" if module else f"``{name}``"
            lines += [f"   * - {ref}", f"     - {summary}"]
        return _parse(self, lines)


class PackageModules(SphinxDirective):
    """One section per module of the package named in the argument.

    Without options: every module below the package (recursively).  With
    ``:modules-only:``: only its direct submodules that are not packages.
    """

    required_arguments = 1
    has_content = False
    option_spec = {"modules-only": directives.flag}

    def run(self) -> list[nodes.Node]:
        package = importlib.import_module(self.arguments[0])
        prefix = package.__name__ + "."
        if "modules-only" in self.options:
            found = [m for m in pkgutil.iter_modules(package.__path__, prefix) if not m.ispkg]
        else:
            found = list(pkgutil.walk_packages(package.__path__, prefix))
        names = sorted(m.name for m in found if not m.name.rsplit(".", 1)[-1].startswith("_"))
        if not names:
            return [nodes.paragraph(text="(none at present)")]
        lines: list[str] = []
        for name in names:
            lines += [
                f"``{name}``",
                "-" * (len(name) + 4),
                "",
                f".. automodule:: {name}",
                f"   :members: {_own_members(name)}".rstrip(),
                "",
            ]
        return _parse(self, lines)


def _own_members(module_name: str) -> str:
    """The names of a module's ``__all__`` that it defines itself ("" without ``__all__``).

    A name that a module re-exports from another (``PlannerInputs`` from
    ``core.planning`` in ``controllers.planner``) is documented once, where
    it is defined.
    """
    module = importlib.import_module(module_name)
    exported = getattr(module, "__all__", None)
    if exported is None:
        return ""
    own = []
    for name in exported:
        obj = getattr(module, name)
        defined_in = getattr(obj, "__module__", None) if callable(obj) else None
        if defined_in in (None, module_name):
            own.append(name)
    return ", ".join(own)


def _parse(directive: SphinxDirective, lines: list[str]) -> list[nodes.Node]:
    source = directive.get_source_info()[0]
    content = StringList(lines, source=source)
    container = nodes.section()
    container.document = directive.state.document
    nested_parse_with_titles(directive.state, content, container)
    return container.children


_MISSING = object()


def _lookup(dotted: str) -> object:
    """The object a dotted path names (module, class, function, attribute or field)."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj: object = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attr in parts[cut:]:
            fields = getattr(obj, "__dataclass_fields__", {})
            annotations = getattr(obj, "__annotations__", {}) if inspect.isclass(obj) else {}
            if hasattr(obj, attr):
                obj = getattr(obj, attr)
            elif attr in fields or attr in annotations:
                obj = (obj, attr)  # a field without a class-level value
            else:
                return _MISSING
        return obj
    return _MISSING


def _canonical(dotted: str, obj: object) -> str | None:
    """Where autodoc documents ``obj``: its defining module and qualified name."""
    if isinstance(obj, tuple):  # (owner class, field name)
        owner, attr = obj
        return f"{owner.__module__}.{owner.__qualname__}.{attr}"
    module, qualname = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
    if isinstance(module, str) and isinstance(qualname, str) and "<" not in qualname:
        return f"{module}.{qualname}"
    return None


def _resolve_package_refs(app, env, node, contnode):  # noqa: ANN001, ANN202 - Sphinx event
    """Resolve re-exported names; warn about references to names that do not exist.

    A docstring may name an object by a path that re-exports it
    (``gaavoid_cosim.run``, ``gaavoid_cosim.world.World``): the reference is
    sent to the module that defines it, where autodoc documents it.  A
    reference into ``gaavoid_cosim`` that names nothing (a module moved, a
    function renamed) is a warning, so the build fails on it.
    """
    if node.get("refdomain") != "py":
        return None
    target = node.get("reftarget", "")
    if node.get("py:module") == "gaavoid_cosim" and target in gaavoid_cosim.__all__:
        target = f"gaavoid_cosim.{target}"  # the package docstring's short names
    if not target.startswith("gaavoid_cosim."):
        return None
    obj = _lookup(target)
    if obj is _MISSING:
        logger.warning("reference to %s, which does not exist", target, location=node)
        return None
    canonical = _canonical(target, obj)
    if canonical is None or canonical == target:
        return None
    node["reftarget"] = canonical
    domain = env.get_domain("py")
    return domain.resolve_xref(
        env, node["refdoc"], app.builder, node["reftype"], canonical, node, contnode
    )


def setup(app):  # noqa: ANN001, ANN201 - Sphinx's extension hook
    app.add_directive("public-api", PublicApi)
    app.connect("missing-reference", _resolve_package_refs)
    app.add_directive("package-modules", PackageModules)
    return {"parallel_read_safe": True}
