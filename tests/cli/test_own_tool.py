"""Your own tool: --model FILE.xml on the commands that build the chain, traced by hash."""

import json
import shutil
import sys
from pathlib import Path

import pytest

from vaisdc_mj.cli import main

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from mdtables import table_problems  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def _tool(tmp_path, name, old, new):
    folder = tmp_path / name
    folder.mkdir()
    text = (ROOT / "models/soft_tool/soft_tool.xml").read_text()
    assert old in text
    (folder / "soft_tool.xml").write_text(text.replace(old, new))
    return folder / "soft_tool.xml"


EI = ('name="bending_stiffness" data="0.25"', 'name="bending_stiffness" data="0.4"')


def test_two_tools_two_provenance_hashes(tmp_path):
    mine = _tool(tmp_path, "mine", *EI)
    same = tmp_path / "same"
    same.mkdir()
    shutil.copy(ROOT / "models/soft_tool/soft_tool.xml", same / "soft_tool.xml")
    rec = {}
    for label, model in (("package", None), ("copy", same / "soft_tool.xml"), ("mine", mine)):
        out = tmp_path / f"lin-{label}"
        args = ["linearize", "--segments", "2", "--forces", "1,2", "--grid", "0", "--out", str(out)]
        assert main(args + ([] if model is None else ["--model", str(model)])) == 0
        rec[label] = json.loads((out / "provenance.json").read_text())["chain"]
    assert rec["package"]["mjcf_sha256"] == rec["copy"]["mjcf_sha256"]  # the same MJCF
    assert rec["mine"]["mjcf_sha256"] != rec["package"]["mjcf_sha256"]
    assert rec["mine"]["values"]["bending_stiffness"] == 0.4
    assert rec["package"]["values"]["bending_stiffness"] == 0.25


def test_own_tool_on_compare_evaluate_and_its_outputs(tmp_path):
    mine = _tool(tmp_path, "mine", *EI)
    out = tmp_path / "cmp"
    assert (
        main(
            [
                "compare",
                "--plant",
                "mujoco",
                "--segments",
                "2",
                "--model",
                str(mine),
                "--controllers",
                "lqr",
                "--no-figures",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    metrics = json.loads((out / "metrics.json").read_text())
    chain = metrics["plant"]["chain"]
    assert chain["values"]["bending_stiffness"] == 0.4 and len(chain["mjcf_sha256"]) == 64
    ev = tmp_path / "ev"
    assert (
        main(
            [
                "evaluate",
                "--task",
                "soft_tool/runout_force",
                "--controllers",
                "lqr",
                "--episodes",
                "1",
                "--segments",
                "2",
                "--time-limit",
                "0.4",
                "--model",
                str(mine),
                "--workers",
                "1",
                "--out",
                str(ev),
            ]
        )
        == 0
    )
    prov = json.loads((ev / "provenance.json").read_text())
    assert prov["chain"]["values"]["bending_stiffness"] == 0.4


@pytest.mark.parametrize(
    ("edit", "word"),
    [
        (
            ('<numeric name="bending_stiffness" data="0.25"/>', ""),
            "no <numeric name='bending_stiffness'>",
        ),
        (
            ('name="bending_stiffness" data="0.25"', 'name="bending_stiffness" data="stiff"'),
            "is not a number",
        ),
        (("<mujoco", "<mujocoo"), "malformed"),
    ],
)
def test_a_bad_own_tool_is_one_line_before_any_write(tmp_path, capsys, edit, word):
    bad = _tool(tmp_path, "bad", *edit)
    out = tmp_path / "o"
    assert (
        main(
            [
                "compare",
                "--plant",
                "mujoco",
                "--model",
                str(bad),
                "--controllers",
                "lqr",
                "--out",
                str(out),
            ]
        )
        == 2
    )
    err = [x for x in capsys.readouterr().err.splitlines() if not x.startswith("[vaisdc-mj]")]
    assert len(err) == 1 and word in err[0], err
    assert not out.exists()


def test_model_is_refused_where_no_chain_is_built(tmp_path, capsys):
    assert (
        main(
            [
                "compare",
                "--plant",
                "paper",
                "--model",
                str(ROOT / "models/soft_tool/soft_tool.xml"),
                "--out",
                str(tmp_path / "o"),
            ]
        )
        == 2
    )
    assert "--model applies to --plant mujoco only" in capsys.readouterr().err


def _onset(out):
    text = (out / "linearize.md").read_text()
    assert not table_problems(text)
    line = next(x for x in text.splitlines() if "Instability onset" in x)
    return float(line.split(":")[1].split("N")[0])


def test_physical_values_on_the_command_line_and_in_a_config(tmp_path):
    # The buckling load scales with EI (Euler: pi^2 EI / 4 L^2 for the clamped column):
    # the flag and a config's [plant] table give the same chain, at 1.6x the default's EI.
    base = ["linearize", "--segments", "3", "--forces", "1,2", "--grid", "0"]
    assert main([*base, "--out", str(tmp_path / "a")]) == 0
    assert main([*base, "--bending-stiffness", "0.4", "--out", str(tmp_path / "b")]) == 0
    cfg = tmp_path / "plant.toml"
    cfg.write_text("[plant]\nbending_stiffness = 0.4\n")
    assert main([*base, "--config", str(cfg), "--out", str(tmp_path / "c")]) == 0
    a, b, c = (_onset(tmp_path / k) for k in "abc")
    assert b == c and b / a == pytest.approx(1.6, rel=0.02)
    rec = [json.loads((tmp_path / k / "provenance.json").read_text())["chain"] for k in "bc"]
    assert rec[0] == rec[1] and rec[0]["values"]["bending_stiffness"] == 0.4


def test_physical_values_reach_the_suite_task(tmp_path):
    rets = {}
    for label, extra in (("nominal", []), ("stiff", ["--bending-stiffness", "0.6"])):
        out = tmp_path / label
        assert (
            main(
                [
                    "evaluate",
                    "--task",
                    "soft_tool/runout_force",
                    "--controllers",
                    "lqr",
                    "--episodes",
                    "2",
                    "--segments",
                    "2",
                    "--time-limit",
                    "1",
                    "--workers",
                    "1",
                    *extra,
                    "--out",
                    str(out),
                ]
            )
            == 0
        )
        ev = json.loads((out / "evaluation.json").read_text())
        rets[label] = [e["return"] for e in ev["controllers"]["lqr"]["per_episode"]]
    assert rets["nominal"] != rets["stiff"]


@pytest.mark.parametrize(
    ("args", "word"),
    [
        (["--bending-stiffness", "-1"], "plant.bending_stiffness=-1.0 is out of range"),
        (["--tissue-friction", "nan"], "invalid value 'nan'; expected a finite number"),
    ],
)
def test_bad_physical_values_are_one_line(tmp_path, capsys, args, word):
    assert main(["linearize", "--segments", "2", *args, "--out", str(tmp_path / "o")]) == 2
    err = [x for x in capsys.readouterr().err.splitlines() if not x.startswith("[vaisdc-mj]")]
    assert len(err) == 1 and word in err[0], err
    assert not (tmp_path / "o").exists()


def test_a_config_with_other_tables_is_refused(tmp_path, capsys):
    cfg = tmp_path / "x.toml"
    cfg.write_text("[plant]\nsegments = 2\n[scenario]\npreset = 'runout'\n")
    assert main(["linearize", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert "reads its [plant] table only" in capsys.readouterr().err
