"""Your own tool: --model FILE.xml on the commands that build the chain, traced by hash."""

import json
import shutil
from pathlib import Path

import pytest

from vaisdc_mj.cli import main

ROOT = Path(__file__).resolve().parents[1]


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
    assert main(["compare", "--plant", "mujoco", "--segments", "2", "--model", str(mine),
                 "--controllers", "lqr", "--no-figures", "--out", str(out)]) == 0  # fmt: skip
    metrics = json.loads((out / "metrics.json").read_text())
    chain = metrics["plant"]["chain"]
    assert chain["values"]["bending_stiffness"] == 0.4 and len(chain["mjcf_sha256"]) == 64
    ev = tmp_path / "ev"
    assert main(["evaluate", "--task", "soft_tool/runout_force", "--controllers", "lqr",
                 "--episodes", "1", "--segments", "2", "--time-limit", "0.4",
                 "--model", str(mine), "--workers", "1", "--out", str(ev)]) == 0  # fmt: skip
    prov = json.loads((ev / "provenance.json").read_text())
    assert prov["chain"]["values"]["bending_stiffness"] == 0.4


@pytest.mark.parametrize(
    ("edit", "word"),
    [
        (('<numeric name="bending_stiffness" data="0.25"/>', ""), "no <numeric name='bending_stiffness'>"),
        (('name="bending_stiffness" data="0.25"', 'name="bending_stiffness" data="stiff"'),
         "is not a number"),
        (("<mujoco", "<mujocoo"), "malformed"),
    ],
)  # fmt: skip
def test_a_bad_own_tool_is_one_line_before_any_write(tmp_path, capsys, edit, word):
    bad = _tool(tmp_path, "bad", *edit)
    out = tmp_path / "o"
    assert main(["compare", "--plant", "mujoco", "--model", str(bad), "--controllers", "lqr",
                 "--out", str(out)]) == 2  # fmt: skip
    err = [x for x in capsys.readouterr().err.splitlines() if not x.startswith("[vaisdc-mj]")]
    assert len(err) == 1 and word in err[0], err
    assert not out.exists()


def test_model_is_refused_where_no_chain_is_built(tmp_path, capsys):
    assert main(["compare", "--plant", "paper", "--model", str(ROOT / "models/soft_tool/soft_tool.xml"),
                 "--out", str(tmp_path / "o")]) == 2  # fmt: skip
    assert "--model applies to --plant mujoco only" in capsys.readouterr().err
