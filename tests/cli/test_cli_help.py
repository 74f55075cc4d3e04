"""The command line's help: every option says what it sets and its default."""

import argparse

from vaisdc_mj.cli import build_parser
from vaisdc_mj.studies.vae.defaults import REPORT_DATASET, REPORT_VAE


def _subparsers():
    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices


def test_every_option_has_help_and_shows_its_default():
    missing, silent = [], []
    for name, sp in _subparsers().items():
        text = sp.format_help()
        for a in sp._actions:
            if isinstance(a, argparse._HelpAction):
                continue
            if not a.help:
                missing.append(f"{name} {a.option_strings or a.dest}")
            elif (
                a.option_strings
                and a.default not in (None, False)
                and "default" not in (sp._get_formatter()._get_help_string(a) or "")
            ):
                silent.append(f"{name} {a.option_strings}")
        assert "(default: %(default)s)" not in text  # (expanded, not left as a template)
    assert not missing and not silent, (missing, silent)


def test_standalone_vae_steps_default_to_the_main_jobs():
    # A user repeating the main job's VAE step by hand gets the main job's model.
    cmds = _subparsers()
    ds = cmds["make-dataset"].parse_args(["--out", "d"])
    assert {k: getattr(ds, k) for k in REPORT_DATASET} == REPORT_DATASET
    tv = cmds["train-vae"].parse_args(["--data", "d", "--out", "c"])
    assert {k: getattr(tv, k) for k in REPORT_VAE} == REPORT_VAE


def test_the_light_catalogues_equal_the_registries():
    from vaisdc_mj.model.design_files import DESIGN_MODELS
    from vaisdc_mj.model.vocabulary import DESIGN_KINDS
    from vaisdc_mj.sim.suite import soft_tool, task_names

    assert DESIGN_KINDS == tuple(DESIGN_MODELS)
    assert task_names("soft_tool") == tuple(soft_tool.SUITE)


def test_help_list_and_refusals_import_nothing_heavy():
    # What `bench cli` times, here as what each answer imports (a speed-free check).
    from vaisdc_mj.bench.startup import HEAVY, heavy_imports

    for args in (
        ["--help"],
        ["list"],
        ["compare", "--controllers", "nope", "--out", "x"],
        ["evaluate", "--task", "soft_tool/nope", "--controllers", "lqr", "--out", "x"],
        ["compare", "--seed", "-1", "--out", "x"],
    ):
        heavy, rc = heavy_imports(args)
        assert rc in (0, 2) and heavy == [], (args, heavy)
    assert "numba" in HEAVY and "mujoco" in HEAVY
