"""Sphinx configuration of the hexloc documentation (``make docs``).

The build runs offline: no intersphinx mapping is configured, so nothing is fetched. The built
site loads nothing from another host either: MathJax comes from the ``sphinx-mathjax-offline``
package (copied into ``_static/mathjax``), the theme's scripts and styles are its own, and the
gallery's timing page keeps its table without the CDN scripts that would sort it. Warnings
are errors (``sphinx-build -W``); the worked examples in ``docs/examples`` are executed by
sphinx-gallery at build time and a failing example fails the build.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import os
import re
import sys
import types
from pathlib import Path

import matplotlib
from sphinx.util import logging

matplotlib.use("Agg")
logger = logging.getLogger("hexloc.docs")

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT / "src"))

project = "hexloc"
author = "the hexloc authors"
copyright = "the hexloc authors"
try:
    from importlib.metadata import version as _version

    release = _version("hexloc")
except Exception:  # pragma: no cover - an uninstalled checkout
    release = "unknown"
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    # MathJax 3 from a PyPI package, served from the site itself (no CDN): formulas render
    # offline. Its files are copied into _static/mathjax when the build succeeds.
    "sphinx-mathjax-offline",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = [
    "_build",
    "api/_*.md",  # generated tables, included by the pages that show them
    "examples/GALLERY_HEADER.rst",  # the gallery header, rendered into auto_examples/
    "**.ipynb_checkpoints",
    "auto_examples/*.ipynb",
    "auto_examples/*.py",
    "auto_examples/*.zip",
    "auto_examples/*.md5",
    "auto_examples/*.json",
    "auto_examples/*.codeobj.json",
]

# --- MyST (Markdown pages) ------------------------------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
myst_dmath_double_inline = True

# --- autodoc / autosummary / numpydoc --------------------------------------------------
autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "none"  # the numpydoc sections carry types, shapes and units
# A method without a docstring of its own is not documented with its parent's: the block
# generator's draws would otherwise show numpy.random.Generator's docstrings, whose
# references to numpy's own documentation cannot resolve offline.
autodoc_inherit_docstrings = False
autosummary_generate = False
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()

# Public modules documented in the API reference, if importable at build time. Modules that
# are added later appear as soon as they exist; a module that is gone is skipped.
API_MODULES = [
    ("hexloc.channel", "Air-to-ground channel"),
    ("hexloc.deployment", "Deployment"),
    ("hexloc.link", "Links, RSSI and RSSI ranging"),
    ("hexloc.selection", "Node selection"),
    ("hexloc.selection.geometry", "Geometry-aware selection"),
    ("hexloc.measurement", "TDoA measurement models"),
    ("hexloc.measurement.waveform", "The waveform model"),
    ("hexloc.measurement.links", "Ranging stds and weights of the selected links"),
    ("hexloc.solvers", "Position solvers"),
    ("hexloc.solvers.gd", "Gradient descent"),
    ("hexloc.solvers.gauss_newton", "Gauss-Newton"),
    ("hexloc.solvers.chan", "Chan and Ho"),
    ("hexloc.solvers.robust", "Robust solvers"),
    ("hexloc.solvers.pairs", "Pairwise TDoA"),
    ("hexloc.bounds", "Cramér-Rao bound"),
    ("hexloc.flight", "Flight: trajectories, links, clocks, tracking"),
    ("hexloc.flight.trajectory", "Trajectories"),
    ("hexloc.flight.channel", "Spatially consistent links"),
    ("hexloc.flight.clock", "Node clocks"),
    ("hexloc.flight.trackers", "Tracker registry"),
    ("hexloc.flight.cv_model", "The filters' motion, measurement and gate models"),
    ("hexloc.flight.tracking", "The EKF"),
    ("hexloc.flight.clock_ekf", "The EKF with clock states"),
    ("hexloc.flight.simulate", "Flight batches"),
    ("hexloc.flight.stream", "The asynchronous tracker"),
    ("hexloc.locate", "Localizing from logs"),
    ("hexloc.locate.log", "Measurement logs"),
    ("hexloc.locate.fixes", "Snapshot fixes"),
    ("hexloc.locate.evaluate", "Evaluation against truth"),
    ("hexloc.locate.output", "Outputs"),
    ("hexloc.locate.synthetic", "A simulated log"),
    ("hexloc.locate.export", "A simulated flight of the paper's system as a log"),
    ("hexloc.plugins", "Plugins"),
    ("hexloc.errors", "Errors"),
    ("hexloc.config", "Run configuration"),
    ("hexloc.experiment", "Experiment engine"),
    ("hexloc.experiment.schema", "Row schema"),
    ("hexloc.experiment.pipeline", "Pipeline steps"),
    ("hexloc.experiment.chunk", "What both pipelines build a chunk from"),
    ("hexloc.experiment.runner", "Runner"),
    ("hexloc.experiment.executors", "Executors"),
    ("hexloc.experiment.store", "Run directory"),
    ("hexloc.experiment.rng", "Random streams per block"),
    ("hexloc.results", "Results layer"),
    ("hexloc.results.schema", "Groups and summary keys"),
    ("hexloc.results.stats", "Statistics"),
    ("hexloc.results.streaming", "Streaming collection"),
    ("hexloc.results.claims", "The paper's claims"),
    ("hexloc.results.edge", "Edge-study tables"),
    ("hexloc.results.nlos", "NLOS-study tables"),
    ("hexloc.results.flight", "Flight summaries"),
    ("hexloc.render", "Figures and report"),
    ("hexloc.render.figures_run", "Run figures"),
    ("hexloc.render.markdown", "report.md"),
]


def _public_names(module) -> list[str]:
    names = getattr(module, "__all__", None)
    if names is None:
        names = [n for n in vars(module) if not n.startswith("_")]
    return list(names)


def _find_spec(name: str):
    try:
        return importlib.util.find_spec(name)
    except ModuleNotFoundError:  # a parent package that does not exist
        return None


def _write_api_pages() -> None:
    """Write docs/api/<module>.rst (automodule with members) for every importable module.

    An object a module re-exports from another documented module is left to that module's
    page (``:exclude-members:``), so that no object is described twice whatever the
    packages re-export.
    """
    api = HERE / "api"
    api.mkdir(exist_ok=True)
    present = [(n, t) for n, t in API_MODULES if _find_spec(n) is not None]
    modules = {n: importlib.import_module(n) for n, _ in present}
    # An object whose own module has no page is described on the first page (in the
    # order above) that offers it.
    owner: dict[int, str] = {}
    for name, _ in present:
        for attr in _public_names(modules[name]):
            obj = getattr(modules[name], attr, None)
            if getattr(obj, "__module__", None) not in modules:
                owner.setdefault(id(obj), name)
    for name, _ in present:
        module = modules[name]
        exclude = []
        for attr in _public_names(module):
            obj = getattr(module, attr, None)
            home = getattr(obj, "__module__", None)
            if home != name and (home in modules or owner.get(id(obj), name) != name):
                exclude.append(attr)
            elif isinstance(obj, types.GenericAlias):
                # A type alias (e.g. ``ChunkRecord = dict[str, Any]``): autodoc would
                # document it as a class and fail on its signature.
                exclude.append(attr)
        text = f"{name}\n{'=' * len(name)}\n\n.. automodule:: {name}\n   :members:\n"
        if exclude:
            text += f"   :exclude-members: {', '.join(sorted(exclude))}\n"
        page = api / f"{name}.rst"
        if not page.exists() or page.read_text() != text:
            page.write_text(text)
    for stale in api.glob("hexloc*.rst"):
        if stale.stem not in modules:
            stale.unlink()
    rows = "\n".join(f"   {name}" for name, _ in present)
    index = (
        "API reference\n=============\n\n"
        "Generated from the docstrings (numpydoc: shapes and units in brackets). Every public\n"
        "module of the package has a page; the table gives each module's first line.\n\n"
        f".. autosummary::\n\n{rows}\n\n"
        f".. toctree::\n   :hidden:\n\n{rows}\n"
    )
    path = api / "index.rst"
    if not path.exists() or path.read_text() != index:
        path.write_text(index)


_write_api_pages()


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|")


def _write_generated_tables() -> None:
    """Write the tables the pages include from the code's own declarations.

    ``docs/api/_row_columns.md``: every per-trial row column from
    :data:`hexloc.experiment.schema.ROW_COLUMNS` (name, Arrow type, meaning); and
    ``docs/api/_summary_keys.md``: a group's keys in ``summary.json`` from
    :mod:`hexloc.results.schema`. Generated at every build, so the pages cannot drift from
    the code.
    """
    from hexloc.experiment import schema
    from hexloc.results import schema as rschema

    lines = ["| column | Arrow type | meaning | |", "| --- | --- | --- | --- |"]
    for c in schema.ROW_COLUMNS:
        notes = ["nullable"] if c.null is not None else []
        notes += ["optional"] if c.optional else []
        lines.append(f"| `{c.name}` | `{c.type}` | {_md_cell(c.doc)} | {', '.join(notes)} |")
    text = "\n".join(lines) + "\n"
    api = HERE / "api"
    api.mkdir(exist_ok=True)
    path = api / "_row_columns.md"
    if not path.exists() or path.read_text() != text:
        path.write_text(text)

    def code(names) -> str:
        return ", ".join(f"`{n}`" for n in names)

    pct = ", ".join(f"{p}" for p in rschema.PERCENTILES)
    text = (
        f"- the group's key: {code(rschema.GROUP_COLUMNS)}"
        f" (and {code(rschema.OPTIONAL_GROUP_COLUMNS)} when the rows carry it);\n"
        f"- then {code(rschema.SUMMARY_KEYS)};\n"
        f"- then the {pct} % points of the horizontal and the vertical error and the 95 %"
        f" interval ends of the 90 % points: {code(rschema.percentile_keys())};\n"
        "- then `rmse_lo`, `rmse_hi` (the RMSE's 95 % interval);\n"
        f"- then the efficiency against the bound, {code(rschema.EFFICIENCY_KEYS)}: RMSE over"
        " the RMS of sqrt(trace CRLB), and the median over trials of each trial's error over"
        " its own sqrt(trace CRLB) with its 95 % order-statistic interval (null where the"
        " rows carry no finite bound);\n"
        "- then `one_sided` and"
        " `mean_azimuth_gap` when the rows carry `azimuth_gap`; and `mean_<column>` for"
        " every registered mean column the rows carry"
        + (f" (registered now: {code(rschema.MEAN_COLUMNS)})" if rschema.MEAN_COLUMNS else "")
        + ".\n"
    )
    path = api / "_summary_keys.md"
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


_write_generated_tables()


def _write_limits_table() -> None:
    """``docs/api/_field_limits.md``: the documented range of every checked config field,
    from the config's single source (``hexloc.config.field_bounds``: the core
    dataclasses' field limits and the config's own), so the table is the
    code's.
    """
    from hexloc import config as cfg

    text = cfg.bounds_markdown()
    path = HERE / "api" / "_field_limits.md"
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


_write_limits_table()


def _write_config_reference() -> None:
    """``docs/api/_config_reference.md``: every config key with its default, unit, allowed
    values and meaning, one table per config table, from
    :func:`hexloc.config.config_reference` (the config models themselves)."""
    from hexloc.config import config_reference

    titles = {
        "": "Top level of the file",
        "scenario": "`[scenario]`",
        "experiments[]": "`[[experiments]]`",
    }
    lines: list[str] = []
    table = None
    for r in config_reference():
        if r["table"] != table:
            table = r["table"]
            title = titles.get(table, f"`{table}`")
            lines += [
                "",
                f"## {title}",
                "",
                "| key | default | unit | allowed values | meaning |",
                "| --- | --- | --- | --- | --- |",
            ]
        cells = [
            f"`{r['key']}`",
            f"`{r['default']}`"
            if r["default"] not in ("required", "unset", "(table)")
            else r["default"],
            r["unit"],
            r["allowed"],
            r["meaning"],
        ]
        lines.append("| " + " | ".join(_md_cell(c) for c in cells) + " |")
    text = "\n".join(lines).lstrip() + "\n"
    path = HERE / "api" / "_config_reference.md"
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


_write_config_reference()


def _check_plugin_page() -> None:
    """Run the plugin tutorial's snippets against the code (a failure fails the build).

    The page's ``# my_rules.py`` Python block is written to a temporary folder as the
    plugin file, its ``# my.toml`` TOML block as the config (with 50 trials), and the
    config is run with one in-process worker: the selector, the solver and the measurement
    model of the page must load, validate and run.
    """
    import shutil
    import tempfile
    import tomllib

    from hexloc import experiment
    from hexloc.experiment.executors import make_executor

    page = (HERE / "plugins.md").read_text()
    blocks = re.findall(r"```(python|toml)\n(.*?)```", page, flags=re.S)
    plugin = next(b for lang, b in blocks if lang == "python" and b.startswith("# my_rules.py"))
    toml = next(b for lang, b in blocks if lang == "toml" and b.startswith("# my.toml"))
    work = Path(tempfile.mkdtemp(prefix="hexloc-docs-plugins-"))
    try:
        (work / "my_rules.py").write_text(plugin)
        data = tomllib.loads(toml)
        data.update(name="docs-plugins", seed=1, trials=50, chunk_size=50, rng_block=25)
        config = experiment.parse_config(data, source="docs/plugins.md", base=work)
        with make_executor("local", workers=1) as executor:
            store = experiment.run(config, work / "run", executor=executor)
        rows = store.read_rows()
        used = set(rows["selector"]) | set(rows["solver"]) | set(rows["measurement"])
        for name in ("farthest_first", "my_gn", "crb_floor"):
            if name not in used:
                raise RuntimeError(f"docs/plugins.md: the run has no rows of {name!r}")
        if rows["error_3d"].isna().all():
            raise RuntimeError("docs/plugins.md: every solve of the page's config failed")
    finally:
        shutil.rmtree(work, ignore_errors=True)


_check_plugin_page()


def _check_config_snippets() -> None:
    """Every TOML snippet of the pages that is a config (has ``[[experiments]]``) must be
    accepted by the config parser (``plugins.md`` is run whole by the check above)."""
    import tomllib

    from hexloc import experiment

    for page in sorted(HERE.glob("**/*.md")):
        if page.name == "plugins.md" or "_build" in page.parts:
            continue
        for block in re.findall(r"```toml\n(.*?)```", page.read_text(), flags=re.S):
            if "[[experiments]]" not in block:
                continue
            where = str(page.relative_to(HERE))
            try:
                data = tomllib.loads(block)
            except tomllib.TOMLDecodeError as exc:
                raise RuntimeError(f"docs/{where}: a TOML snippet does not parse: {exc}") from None
            data.setdefault("name", "docs-snippet")
            experiment.parse_config(data, source=f"docs/{where}")


_check_config_snippets()

# Docstrings of the current code that the -W build cannot take as they are. Each entry is
# narrow (one message category) and is listed for a fix in the source.
#
# ref.citation: a module docstring's References are cited from its functions' docstrings
# ("Eq. 1 in [3]_"), not from the module docstring itself, which Sphinx reports as an
# unreferenced citation on the module's page. The functions get the entries they cite
# copied in (see _module_references below), so every citation resolves.
#
# hexloc.self_contained: a docstring that points outside the repository (an internal
# specification, design notes or issue numbers) instead of the paper or these pages. The
# check runs on every docstring and fails the build.
suppress_warnings: list[str] = ["ref.citation"]
nitpick_ignore: list[tuple[str, str]] = []

_CITE_USE = re.compile(r"\[([A-Za-z0-9]+)\]_")
_CITE_DEF = re.compile(r"^\.\. \[([A-Za-z0-9]+)\]")


def _reference_entries(doc: str | None) -> dict[str, list[str]]:
    """The ``.. [n] ...`` entries of a docstring's References section, by label."""
    if not doc:
        return {}
    lines = inspect.cleandoc(doc).splitlines()
    out: dict[str, list[str]] = {}
    current: list[str] | None = None
    for line in lines:
        m = _CITE_DEF.match(line)
        if m:
            current = out.setdefault(m.group(1), [])
            current.append(line)
        elif current is not None and line.startswith(" ") and line.strip():
            current.append(line)
        else:
            current = None
    return out


def _module_references(app, what, name, obj, options, lines) -> None:
    """Copy into a docstring the module-level references it cites but does not define.

    The code cites its module's reference list from function docstrings (pvlib style would
    repeat the list in each function). numpydoc renames citations per docstring, so such a
    citation would not resolve; the entries are appended as the docstring's own References.
    """
    if what == "module" or not lines:
        return
    used = set(_CITE_USE.findall("\n".join(lines)))
    defined = {m.group(1) for line in lines if (m := _CITE_DEF.match(line.strip()))}
    missing = sorted(used - defined)
    if not missing:
        return
    modname = getattr(obj, "__module__", None) or name.rsplit(".", 1)[0]
    module = sys.modules.get(modname)
    entries = _reference_entries(getattr(module, "__doc__", None))
    extra = [line for label in missing for line in entries.get(label, [])]
    if not extra:
        return
    for i, line in enumerate(lines[:-1]):
        if line.strip() == "References" and set(lines[i + 1].strip()) == {"-"}:
            lines[i + 2 : i + 2] = extra
            return
    lines.extend(["", "References", "----------", *extra])


# "SPEC" in capitals only: a parameter may well be called ``spec``.
# (the folder name is written as a character class so that the pattern does not match itself)
_OUTSIDE = re.compile(r"(?-i:\bSPEC\b)|shared[/]|DESIGN\.md|\bissues? \d+", re.IGNORECASE)


def _self_contained(app, what, name, obj, options, lines) -> None:
    """Warn about a docstring that cites something a user of the package never sees."""
    for i, line in enumerate(lines):
        m = _OUTSIDE.search(line)
        if m:
            logger.warning(
                "docstring of %s cites %r outside the repository (line %d): %s",
                name,
                m.group(0),
                i + 1,
                line.strip(),
                type="hexloc",
                subtype="self_contained",
            )


def _self_contained_page(app, docname, source) -> None:
    """Warn about a page of these docs that cites something a user never sees."""
    for i, line in enumerate(source[0].splitlines()):
        m = _OUTSIDE.search(line)
        if m:
            logger.warning(
                "page %s cites %r outside the repository (line %d): %s",
                docname,
                m.group(0),
                i + 1,
                line.strip(),
                type="hexloc",
                subtype="self_contained",
            )


def _strip_gallery_cdn(app, docname, source) -> None:
    """Drop the raw HTML block of sphinx-gallery's timing pages (``sg_execution_times``).

    The block loads jQuery, DataTables and Bootstrap from CDNs to make the table sortable;
    offline it would only fail. The table itself stays.
    """
    if not docname.endswith("sg_execution_times"):
        return
    lines = source[0].splitlines(keepends=True)
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == ".. raw:: html")
        end = next(i for i in range(start, len(lines)) if lines[i].strip() == ".. list-table::")
    except StopIteration:
        return
    source[0] = "".join(lines[:start] + lines[end:])


def setup(app):
    app.connect("source-read", _self_contained_page)
    app.connect("source-read", _strip_gallery_cdn)
    # Before numpydoc (priority 500), which parses and renames the References section.
    app.connect("autodoc-process-docstring", _module_references, priority=100)
    app.connect("autodoc-process-docstring", _self_contained, priority=100)


# --- sphinx-gallery ---------------------------------------------------------------------
sphinx_gallery_conf = {
    "examples_dirs": ["examples"],
    "gallery_dirs": ["auto_examples"],
    "filename_pattern": r"/plot_",
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "matplotlib_animations": False,
    "image_scrapers": ("matplotlib",),
    "reset_modules": ("matplotlib",),
    "show_memory": False,
    # Re-run every example on every build, so the gallery always shows the current code.
    "run_stale_examples": True,
    # HEXLOC_DOCS_PLOT_GALLERY=False builds the pages without running the examples (a quick
    # look at the text only; make docs and CI always run them).
    "plot_gallery": os.environ.get("HEXLOC_DOCS_PLOT_GALLERY", "True"),
}

# --- HTML -------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"


def _short_version(full: str) -> str:
    """The version for the site title: ``0.1.1.dev317+gdb51eabae`` -> ``0.1.1.dev``
    (the full one, with the commit, stays in ``release`` and the footer)."""
    try:
        from packaging.version import Version

        v = Version(full)
    except Exception:
        return full.split("+")[0][:12]
    return v.base_version + (".dev" if v.is_devrelease else "")


html_title = f"hexloc {_short_version(release)}"
html_static_path: list[str] = ["_static"]
html_css_files = ["hexloc.css"]
html_theme_options = {
    # Twelve top-level pages do not fit one navbar row at 1280 px: four, then "More".
    "header_links_before_dropdown": 4,
    "navigation_depth": 3,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
}
html_show_sourcelink = False
# Set by sphinx-mathjax-offline too; stated here so that no default CDN address can return.
mathjax_path = "mathjax/tex-chtml.js"
html_last_updated_fmt = None
