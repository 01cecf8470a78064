"""Sphinx configuration: the user guide, theory and design pages (MyST Markdown) and the API
reference generated from the docstrings (autodoc).  Build: `make docs`."""

import os
import sys

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, ROOT)  # the source tree's mpdem_petsc, not an installed copy

project = "mpdem_petsc"
author = "mpdem_petsc contributors"
copyright = "2026, mpdem_petsc contributors"

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon"]
source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]

# MyST: $…$ is not math here (the docs write formulas in plain Unicode), anchors for ## and ###
# headings so that links such as errors.md#exit-codes resolve, fenced ```{directive} blocks
myst_enable_extensions = ["colon_fence"]
myst_heading_anchors = 4

# autodoc: the docstrings are plain prose with Unicode formulas and `backticks` (Markdown
# style), not strict reST; napoleon reads their Args/Returns sections where there are any
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}
autodoc_member_order = "bysource"
autodoc_docstring_signature = True
autodoc_typehints = "description"
autodoc_mock_imports = []
default_role = "literal"  # `name` in a docstring is code, as the project writes it

html_theme = "alabaster"
html_title = "mpdem_petsc"


# --------------------------------------------------------------------------------------------
# Links from the docs to files of the repository outside docs/ (README.md, bench/REPORT.md …):
# MyST takes a link to any .md file for a document and warns that there is none.  They become
# plain links to the file in the checkout, relative to the built page (docs/_build/html/…), so
# the site copies nothing and a reader of the site opens the file the link names; the
# reference checker (tests/test_packaging.py) sees that every one of them exists.
from docutils import nodes  # noqa: E402
from sphinx import addnodes  # noqa: E402
from sphinx.transforms import SphinxTransform  # noqa: E402


class RepositoryFileLinks(SphinxTransform):
    default_priority = 200

    def apply(self, **kwargs):
        srcdir = str(self.env.srcdir)
        page_dir = os.path.join(str(self.app.outdir), os.path.dirname(self.env.docname))
        for node in list(self.document.findall(addnodes.pending_xref)):
            target = node.get("reftarget", "")
            if node.get("reftype") != "myst" or node.get("refdomain") != "doc" or not os.path.isabs(target):
                continue
            path = target + ".md"
            if os.path.commonpath([path, srcdir]) == srcdir or not os.path.isfile(path):
                continue
            uri = os.path.relpath(path, page_dir) + ("#" + node["reftargetid"] if node.get("reftargetid") else "")
            new = nodes.reference("", "", refuri=uri, internal=False)
            new += node.children or [nodes.literal(text=os.path.relpath(path, ROOT))]
            node.replace_self(new)


# --------------------------------------------------------------------------------------------
# Docstrings: the project writes them as plain prose with Unicode formulas, `name` for code
# and indented blocks for equations and tables, not as reST.  Before autodoc hands them to
# docutils: every indented block is shown as it is written (a literal block), and the
# characters reST would read as markup in prose (|x| substitutions, a trailing _ link, a lone
# * emphasis) are escaped.  Nothing of a docstring is dropped or reworded.
import re  # noqa: E402

_ESCAPE = re.compile(r"(\|)|(\*)|((?<=\w)_(?![\w`]))")


def _escape(line: str) -> str:
    out, parts = [], re.split(r"(``[^`]*``|`[^`]*`)", line)
    for k, part in enumerate(parts):  # code spans stay as they are
        out.append(part if k % 2 else _ESCAPE.sub(lambda m: "\\" + m.group(0), part))
    return "".join(out)


def plain_docstring(app, what, name, obj, options, lines):
    base = min((len(ln) - len(ln.lstrip()) for ln in lines if ln.strip()), default=0)
    text = [ln[base:] for ln in lines]
    # a table drawn with ===== rules (a reST simple table whose cells overrun their columns)
    rules = [k for k, ln in enumerate(text) if re.fullmatch(r"=+( +=+)+", ln.strip())]
    if rules:
        text[rules[0]:rules[-1] + 1] = ["  " + ln for ln in text[rules[0]:rules[-1] + 1]]
    out, in_block = [], False
    for k, ln in enumerate(text):
        indented = ln.startswith(" ") and ln.strip() != ""
        if indented and not in_block:
            bullet = out and re.match(r"\s*([*-]|\d+\.) ", out[-1] if out[-1].strip() else "")
            if not bullet:
                if out and out[-1].strip():
                    out.append("")
                out += ["::", ""]
                in_block = True
        elif in_block and ln.strip() and not ln.startswith(" "):
            out.append("")
            in_block = False
        out.append(ln if in_block else _escape(ln))
    lines[:] = out


# --------------------------------------------------------------------------------------------
# ```{scene-parameters}``` in a page: the table of every scene parameter, generated from the
# schema the driver checks against (name, unit, allowed range, help line, the models that
# read it), so the CLI reference cannot drift from the code.
from docutils.statemachine import StringList  # noqa: E402
from sphinx.util.docutils import SphinxDirective  # noqa: E402


def _schema():
    try:
        from mpdem_petsc.scene import schema
    except ImportError:  # the flat layout before issue 21
        from mpdem_petsc import schema
    return schema


class SceneParameters(SphinxDirective):
    def run(self):
        schema = _schema()
        models = schema.MODEL_KEYS
        cell = lambda t: str(t).replace("|", "\\|")  # noqa: E731
        rows = ["| option | unit | allowed | what | models |", "|---|---|---|---|---|"]
        for name, prm in schema.PARAMS.items():
            used = [m for m, keys in models.items() if name in keys]
            which = "all" if len(used) == len(models) else ", ".join(used)
            rows.append(f"| `-{name}` | {cell(prm.unit)} | {cell(prm.describe_range())} | {cell(prm.help)} | {which} |")
        node = nodes.container()
        self.state.nested_parse(StringList(rows, source="scene/schema.py"), self.content_offset, node)
        return node.children


def setup(app):
    app.add_transform(RepositoryFileLinks)
    app.add_directive("scene-parameters", SceneParameters)
    app.connect("autodoc-process-docstring", plain_docstring)
