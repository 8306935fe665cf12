"""Text that lists what the code defines (Table II rows, commands, nodes, torch's memory cost)
lists all of it, from the code's own list where it can (issue 33, "Bugs seen while reading")."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest
from helpers.package import setup_nodes
from helpers.process import modules_loaded

from radar_repr_ros.cli.main import COMMANDS, build_parser
from radar_repr_ros.rows import KINDS, ROW_NAMES, ROWS

PACKAGE = Path(__file__).resolve().parents[1] / "radar_repr_ros"


def _subparser(name: str) -> argparse.ArgumentParser:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


def _help_of(parser: argparse.ArgumentParser, option: str) -> str:
    action = next(a for a in parser._actions if option in a.option_strings)
    return " ".join((action.help or "").split())


def test_evaluate_methods_help_names_every_table_ii_row():
    """Before: the help listed radar, RDVAE, RAVAE, CVAE, CVAE+FFT: not RD+RAVAE, the default."""
    evaluate = _subparser("evaluate")
    listed = _help_of(evaluate, "--methods").split(":", 1)[1].split("(default")[0]
    assert [m.strip() for m in listed.split(",")] == list(ROW_NAMES)
    description = " ".join((evaluate.description or "").split())
    assert all(ROWS[k] in description for k in KINDS), description


def test_train_help_names_every_model_kind():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    help_of = {a.dest: a.help for a in sub._choices_actions}
    assert all(kind in help_of["train"] for kind in KINDS), help_of["train"]


def test_models_docstring_names_every_learned_row():
    import radar_repr_ros.models as models

    doc = " ".join((models.__doc__ or "").split())
    assert [r for r in ROWS.values() if r not in doc] == []


def test_cli_description_names_every_command():
    """Before: it named simulate, info, import-h5 and bench only."""
    description = build_parser().description or ""
    assert [c for c in COMMANDS if c not in description] == []


def test_building_the_parser_imports_no_heavy_module():
    """What main.py's docstring promises: every command module is imported for ``--help``, and
    none of them imports numpy, torch or rclpy at its top (``radar-repr info`` pays for no
    torch)."""
    code = "from radar_repr_ros.cli.main import build_parser; build_parser()"
    assert modules_loaded(code, ("numpy", "torch", "rclpy", "scipy")) == []


def test_node_modules_are_exactly_setup_py_nodes():
    """setup.py's NODES is the one list of node executables (nodes/__init__.py had a second one,
    unused and without viz_node): every ``nodes/*_node.py`` is installed, every installed node
    has a module and a class for the graph."""
    from radar_repr_ros import nodes
    from radar_repr_ros.nodes.graph import MODULES

    on_disk = sorted(p.stem for p in (PACKAGE / "nodes").glob("*_node.py"))
    assert sorted(setup_nodes()) == on_disk
    assert sorted(MODULES) == on_disk
    assert not hasattr(nodes, "NODES")  # no second list to drift


#: "~N MB" / "about N MB" within this many characters of the word torch
_NEAR = 160


def _torch_memory_figures() -> dict[str, set[str]]:
    figures: dict[str, set[str]] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_text(encoding="utf-8")
        for m in re.finditer(r"(?:~|about )(\d+) MB", text):
            around = text[max(0, m.start() - _NEAR) : m.end() + _NEAR]
            if "torch" in around:
                figures.setdefault(m.group(1), set()).add(path.relative_to(PACKAGE).as_posix())
    return figures


def test_torch_memory_cost_is_one_figure():
    """Before: 190, 200, 220 and 250 MB in four docstrings.  The figure (~190 MB) and how it was
    measured are in radar_repr_ros/models/runtime_choice.py's docstring."""
    figures = _torch_memory_figures()
    assert set(figures) == {"190"}, figures
    assert "models/runtime_choice.py" in figures["190"]


@pytest.mark.parametrize("figure", ["250", "200"])
def test_torch_figure_check_sees_a_second_figure(figure, monkeypatch, tmp_path):
    """The check above can fail: a planted docstring with another figure is found."""
    (tmp_path / "nodes").mkdir()
    (tmp_path / "nodes" / "planted.py").write_text(f'"""keeps torch (~{figure} MB) out."""\n')
    monkeypatch.setattr(f"{__name__}.PACKAGE", tmp_path)
    assert _torch_memory_figures() == {figure: {"nodes/planted.py"}}
