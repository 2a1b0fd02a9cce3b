"""Sphinx configuration of the torchrl-sail documentation.

Build (warnings are errors)::

    python -m sphinx -W --keep-going -b html docs docs/_build/html

Generated at build time, never committed: the API stubs (``api/generated/``), the
executed tutorials (``gallery/``) and the option tables of the algorithm pages
(``algorithms/generated/``, read from the package's ``conf/`` YAML files).
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))  # the checkout's torchrl_sail, not an installed copy

import torchrl_sail  # noqa: E402

project = "torchrl-sail"
author = "torchrl-sail contributors"
copyright = "torchrl-sail contributors"
release = torchrl_sail.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "sg_execution_times.rst", "gallery/*.ipynb",
                    "algorithms/generated/*"]  # the option tables are included by the algorithm pages
templates_path = ["_templates"]

html_theme = "furo"
html_title = f"torchrl-sail {release}"

# Markdown pages: $...$ maths, ::: fences, anchors for headings (links like page.md#section).
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# The API reference: a stub per public name (each subpackage's __all__), generated at build time.
autosummary_generate = True
autosummary_ignore_module_all = False
autosummary_imported_members = True
autodoc_typehints = "description"
autodoc_member_order = "bysource"
# Our classes subclass TorchRL / torch classes (LossModule, Optimizer, Collector, Transform) whose
# docstrings are written for those projects' builds (their own roles and cross-references); an
# override of ours without a docstring shows no text rather than the parent's.
autodoc_inherit_docstrings = False
autodoc_default_options = {"members": True, "show-inheritance": True, "inherited-members": False}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False

# A name two documented modules export (TDDivergenceError: objectives and updaters; SAILTrainer: trainer
# and trainer.loop) is documented once; the other pages list it without a stub.
API_PACKAGES = ["objectives", "updaters", "trainer", "data", "modules", "optim", "scores", "tabular", "envs",
                "baselines", "integrations", "verify"]
# Modules with public names their subpackage does not re-export (docs/api.md lists them too).
API_MODULES = ["updaters.mlp_semi_gradient", "updaters.captured_step", "updaters.divergence", "trainer.loop",
               "trainer.rounds", "trainer.interrupt", "data.episodes", "data.offpolicy", "modules.discriminators",
               "modules.mlp_layout", "modules.standardize", "tabular.collector", "tabular.diagnostics",
               "tabular.exact", "tabular.mdp", "envs.bipedal", "baselines.relent_irl", "data.demonstrations",
               "demos", "domains.gym", "reporting.aggregate", "reporting.figures"]


def _elsewhere() -> dict[str, list[str]]:
    """``{package: [names documented on another package's page]}`` for classes and functions two
    of the documented (sub)packages export: each is documented once, where its home is the first
    listed package that contains its defining module."""
    import importlib
    import inspect

    owners = {}
    for short in API_PACKAGES + API_MODULES:
        pkg = f"torchrl_sail.{short}"
        mod = importlib.import_module(pkg)
        for name in getattr(mod, "__all__", []):
            obj = getattr(mod, name)
            if inspect.isclass(obj) or inspect.isfunction(obj):
                owners.setdefault(id(obj), []).append((pkg, name, obj))
    out = {}
    for entries in owners.values():
        if len(entries) < 2:
            continue
        home = next((p for p, _, o in entries if o.__module__ == p or o.__module__.startswith(p + ".")), entries[0][0])
        for pkg, name, _ in entries:
            if pkg != home:
                out.setdefault(pkg, []).append(name)
    return out


autosummary_context = {"elsewhere": _elsewhere()}

# Executed tutorials: docs/tutorials/*.py, each on tiny settings (seconds).
sphinx_gallery_conf = {
    "examples_dirs": ["tutorials"],
    "gallery_dirs": ["gallery"],
    "filename_pattern": r".*\.py$",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "reset_modules": ("matplotlib",),
    "abort_on_example_error": True,
    "plot_gallery": os.environ.get("SAIL_DOCS_GALLERY", "True"),
    "write_computation_times": False,
}


# --------------------------------------------------------------------------------------------
# Option tables of the algorithm pages, read from torchrl_sail/conf/ at build time.

CONF = ROOT / "torchrl_sail" / "conf"
_LINE = re.compile(r"^(?P<indent> *)(?P<key>[A-Za-z_][\w]*):(?P<value>[^#]*?)\s*(?:#\s?(?P<comment>.*))?$")


def _yaml_options(path: Path) -> list[tuple[str, str, str]]:
    """``(dotted key, default, comment)`` of every leaf of a conf YAML file, in file order."""
    rows, stack = [], []
    for raw in path.read_text().splitlines():
        if not raw.strip() or raw.lstrip().startswith("#") or raw.lstrip().startswith("-"):
            continue
        m = _LINE.match(raw)
        if m is None:
            continue
        depth = len(m["indent"]) // 2
        stack = stack[:depth] + [m["key"]]
        value = m["value"].strip()
        if value == "" or m["key"] == "defaults":
            continue  # a group (its leaves follow)
        key = ".".join(stack)
        if key.startswith("hydra."):
            continue
        if key == "algo.name" or key == "domain.name":
            continue
        rows.append((key, value, (m["comment"] or "").strip()))
    return rows


# Options whose YAML lines carry no comment anywhere in conf/.
_TEXT = {
    "resume": "continue from <run dir>/checkpoint.pt (same hydra.run.dir)",
    "trainer.iterations": "iterations (SAIL) or rounds (GAIL, SQIL: one collector batch each)",
    "trainer.log_interval": "iterations between log lines",
    "algo.mu_decay": "mu_mode=ema: the moving average's decay",
    "seed": "training seed (also the demonstrations' and the evaluation's, unless set)",
    "algo.ppo_epochs": "PPO epochs over each round's batch",
    "algo.ppo_minibatch": "PPO minibatch size",
    "algo.entropy_coef": "PPO entropy bonus",
    "algo.clip_epsilon": "PPO's clipping range",
    "algo.critic_coef": "weight of the value loss",
    "algo.max_grad_norm": "gradient-norm clip of the PPO step",
    "algo.lmbda": "GAE lambda",
    "algo.trials": "independent sample sets (trials) per run; each bounded below by the supervised return",
    "algo.episodes_per_round": "episodes of the current policy labelled by the oracle per round",
    "domain.value_hidden": "GAIL's value network (hidden sizes)",
    "domain.qvalue_hidden": "SQIL's Q networks (hidden sizes)",
    "domain.disc_hidden": "GAIL's discriminator (hidden sizes)",
    "domain.checkpoints.bc": "mode=eval: the BC policy file",
    "domain.checkpoints.sail": "mode=eval: the SAIL policy file",
    "domain.checkpoints.dagger": "mode=eval: the DAgger policy file",
    "domain.checkpoints.oracle": "mode=eval: the oracle policy file",
    "domain.eval_num_envs": "walkers per batched evaluation",
    "domain.bc_batch_size": "behaviour cloning's minibatch",
    "domain.activation": "the policy's hidden activation",
    "domain.env_id": "the gymnasium environment id",
    "demos.seed": "seed of the generated oracle demonstrations",
    "domain.track.height": "grid height (y in 0..height-1)",
    "domain.track.start": "the start position (x, y); the start velocity is (0, 0)",
    "domain.track.off_x_max": "x > off_x_max is off-track",
    "domain.track.off_y_max": "y > off_y_max is off-track",
    "domain.track.inner_x": "exclusive x bounds of the off-track infield",
    "domain.track.inner_y": "exclusive y bounds of the off-track infield",
    "domain.track.off_track_penalty": "reward of a step that lands off-track",
    "domain.track.finish_reward": "reward of completing the lap (the episode ends)",
    "domain.track.wrong_way_penalty": "reward of crossing the finish line the wrong way",
    "domain.track.off_track_finish_ends": "whether a finish that lands off-track ends the episode (the author's code: no)",
}


def _described(rows, comments):
    """Rows with an empty comment take the key's comment from another conf file (or _TEXT)."""
    return [(k, v, c or comments.get(k) or _TEXT.get(k, "")) for k, v, c in rows]


def _all_comments() -> dict[str, str]:
    out = {}
    for path in sorted(CONF.rglob("*.yaml")):
        for key, _, comment in _yaml_options(path):
            if comment and key not in out:
                out[key] = comment
    return out


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|")


def _options_table(rows) -> list[str]:
    out = ["| option | default | what it does |", "|---|---|---|"]
    for key, value, comment in rows:
        out.append(f"| `{key}` | `{_md_cell(value)}` | {_md_cell(comment)} |")
    return out


def write_option_tables(app=None) -> None:
    """``algorithms/generated/<algo>.md``: the algorithm's options and each domain's overrides."""
    out_dir = DOCS / "algorithms" / "generated"
    out_dir.mkdir(parents=True, exist_ok=True)
    comments = _all_comments()
    for algo_file in sorted((CONF / "algo").glob("*.yaml")):
        name = algo_file.stem
        lines = [f"Defaults of `algo={name}` (`torchrl_sail/conf/algo/{name}.yaml`):", ""]
        lines += _options_table(_described(_yaml_options(algo_file), comments))
        for pair in sorted((CONF / "algo_domain").glob(f"{name}_*.yaml")):
            domain = pair.stem[len(name) + 1:]
            if not (CONF / "domain" / f"{domain}.yaml").exists():
                continue  # a longer algorithm's file (sail_reuse_walker under sail)
            rows = _described(_yaml_options(pair), comments)
            if not rows:
                continue  # an alias file that only includes another
            lines += ["", f"With `domain={domain}` these replace or add to them "
                          f"(`torchrl_sail/conf/algo_domain/{pair.name}`):", ""]
            lines += _options_table(rows)
        (out_dir / f"{name}.md").write_text("\n".join(lines) + "\n")
    for group in ("domain", "top"):
        files = sorted((CONF / "domain").glob("*.yaml")) if group == "domain" else [CONF / "config.yaml"]
        lines = []
        for path in files:
            rows = _described(_yaml_options(path), comments)
            if not rows:
                continue
            where = f"conf/domain/{path.name}" if group == "domain" else "conf/config.yaml"
            title = f"`domain={path.stem}`" if group == "domain" else "Top-level options"
            lines += [f"#### {title}", "", f"(`torchrl_sail/{where}`)", ""] + _options_table(rows) + [""]
        (out_dir / f"_{group}_options.md").write_text("\n".join(lines) + "\n")


write_option_tables()


# --------------------------------------------------------------------------------------------
# Links from a page to repository files outside docs/ (e.g. the study record, ../../studies/walker/)
# work on GitHub as written. In the built site they point to the repository's web view when
# SAIL_DOCS_REPO_URL is set (e.g. https://github.com/OWNER/torchrl-sail/tree/main), else the
# path is shown as code without a link.
_LINK = re.compile(r"\[(?P<text>[^\]]+)\]\((?P<target>\.\./[^)\s]+)\)")
REPO_URL = os.environ.get("SAIL_DOCS_REPO_URL", "").rstrip("/")


def _outside_links(app, docname, source):
    page_dir = (DOCS / docname).parent

    def fix(m):
        target = (page_dir / m["target"]).resolve()
        try:
            target.relative_to(DOCS)
            return m[0]  # a page or file of the site: Sphinx resolves it
        except ValueError:
            pass
        rel = target.relative_to(ROOT).as_posix() + ("/" if m["target"].endswith("/") else "")
        return f"[{m['text']}]({REPO_URL}/{rel})" if REPO_URL else m["text"]

    source[0] = _LINK.sub(fix, source[0])


def setup(app):
    app.connect("source-read", _outside_links)
