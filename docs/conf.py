"""Sphinx configuration of the project's documentation site (``make -C docs html``).

The pages are the Markdown notes of docs/ (myst), the tutorial notebook rendered with its stored
outputs (myst-nb, not executed: the build stays fast), and the API reference generated from the
docstrings of every module of ``teleop_drake`` (autodoc + autosummary, docstrings read by napoleon).
"""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

project = "teleop_drake"
author = "teleop_drake contributors"
copyright = "teleop_drake contributors"

extensions = [
    "myst_nb",                   # Markdown pages (myst-parser) and the notebook
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",       # NumPy- and Google-style sections in docstrings
    "sphinx.ext.mathjax",
]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "**.ipynb_checkpoints", "api/_generated/**.md"]

# the notebook is rendered with the outputs it stores; it is run by tests/test_tutorial*.py
nb_execution_mode = "off"
myst_enable_extensions = ["dollarmath", "amsmath", "deflist"]
myst_heading_anchors = 3

autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": True,
                           "member-order": "bysource"}
autodoc_typehints = "description"
autodoc_member_order = "bysource"
# docstrings are written in the project's own plain style (NumPy-like sections where there are any)
napoleon_numpy_docstring = True
napoleon_google_docstring = False
napoleon_use_rtype = False

html_theme = "alabaster"
html_title = "teleop_drake"
html_static_path = []
templates_path = ["_templates"]


# --- the docstrings' plain-text notation -----------------------------------------------------------
# The docstrings write mathematics as plain text: |e_k|, ‖x‖, τ*_l, a * b.  In reStructuredText a
# "|" opens a substitution and a lone "*" an emphasis, so the reference would warn (and the build,
# with -W, fail) on text that reads correctly in help().  Outside ``literals``, `roles` and math, the
# hook below escapes every "|" and every "*" that is not part of a *word* or **word** pair.
import re  # noqa: E402

_KEEP = re.compile(r"(``.+?``|:\w+:`[^`]*`|`[^`]*`_?|\*\*(?=\S)[^*\n]+?(?<=\S)\*\*(?![\w*])"
                   r"|(?<![\w*\\])\*(?=[^\s*])[^*\n]+?(?<=[^\s*\\])\*(?![\w*]))")


_TRAILING_UNDERSCORE = re.compile(r"(?<=\w)_(?=[^\w]|$)")     # tau_* is no hyperlink reference


def _plain(text: str) -> str:
    text = text.replace("\\", "\\\\").replace("|", "\\|").replace("*", "\\*")
    return _TRAILING_UNDERSCORE.sub(r"\\_", text)


_AFTER_OK = set(" \t-.,:;!?\\/'\")]}>")        # what may follow (precede) inline markup in RST
_BEFORE_OK = set(" \t-:/'\"<([{")


def _escape(line: str) -> str:
    out, at = [], 0
    for m in _KEEP.finditer(line):
        out.append(_plain(line[at:m.start()]))
        before = line[m.start() - 1] if m.start() else " "
        after = line[m.end()] if m.end() < len(line) else " "
        # ``x``^2 or x``y``: an escaped space (which renders as nothing) keeps the markup recognised
        out.append(("\\ " if before not in _BEFORE_OK else "") + m.group(0)
                   + ("\\ " if after not in _AFTER_OK else ""))
        at = m.end()
    out.append(_plain(line[at:]))
    return "".join(out)


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


_RELATIVE = re.compile(r"(:(?:mod|func|class|meth|data|attr|obj):`~?)\.(?=\w)")


def _package_of(what, name, obj) -> str:
    """The package a relative reference (:mod:`.cli`) in this docstring is relative to."""
    module = name if what == "module" else getattr(obj, "__module__", None) or name.rsplit(".", 1)[0]
    is_package = what == "module" and hasattr(obj, "__path__")
    return module if is_package else module.rsplit(".", 1)[0]


def _plain_text_docstring(app, what, name, obj, options, lines):
    package = _package_of(what, name, obj)
    lines[:] = [_RELATIVE.sub(lambda m: f"{m.group(1)}{package}.", line) for line in lines]
    in_block = False
    for k, line in enumerate(lines):
        stripped = line.strip()
        if in_block:
            if stripped and not line.startswith((" ", "\t")):
                in_block = False
            else:
                continue
        if stripped.endswith("::") or stripped.startswith((".. ", ">>>")):
            in_block = stripped.endswith("::") or stripped.startswith(".. ")
            continue
        lines[k] = _escape(line)
    # a change of indentation without a blank line (a plain-text list of commands, a hanging
    # continuation) is an error in reStructuredText: the blank line is put in
    out, previous = [], ""
    for line in lines:
        if line.strip() and previous.strip() and _indent(line) != _indent(previous) \
                and not previous.rstrip().endswith("::") and not previous.lstrip().startswith((".. ", "- ", "* ")):
            out.append("")
        out.append(line)
        previous = line
    lines[:] = out


def setup(app):
    app.connect("autodoc-process-docstring", _plain_text_docstring)
