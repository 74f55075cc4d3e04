import json
import subprocess
import sys

import pytest

from vaisdc_mj.cli import main


def _err(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    return [line for line in err if not line.startswith("[vaisdc-mj]")]


@pytest.mark.parametrize(
    "args, word",
    [
        (["compare", "--controllers", "pid,nope"], "unknown controller 'nope'"),
        (["compare", "--scenario", "tsunami"], "unknown scenario 'tsunami'"),
        (["compare", "--plant", "rubber"], "unknown plant 'rubber'"),
    ],
)
def test_bad_names_exit_2_with_one_line(capsys, tmp_path, args, word):
    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    lines = _err(capsys)
    assert len(lines) == 1 and word in lines[0] and lines[0].startswith("vaisdc-mj: error:")


CONFIGS = {
    "malformed": ("[model\nM = 1", "not valid TOML"),
    "mass": ("[model]\nM = 0.0", "model.M"),
    "length": ("[model]\nl = -0.5", "model.l"),
    "nc": ("[controllers.mpc]\nhorizon = 5\ncontrol_horizon = 8", "control_horizon"),
    "q": ("[controllers.mpc]\nQ = [1.0, 1.0, -5.0, 1.0]", "positive semi-definite"),
    "r": ("[controllers.lqr]\nR = 0.0", "lqr.R"),
    "bounds": ("[controllers.mpc]\nu_min = 3.0\nu_max = -3.0", "u_min"),
    "dt": ("[scenario]\ndt = -0.02", "scenario.dt"),
    "dt_nan": ("[scenario]\ndt = nan", "scenario.dt"),
    "nan_state": ("[scenario]\ninitial_state = [0.0, nan, 0.0, 0.0]", "initial_state"),
    "unknown_key": ("[scenario]\nspeed = 3", "unknown setting scenario.speed"),
    "unknown_table": ("[solver]\nx = 1", "unknown config table 'solver'"),
    "wrong_type": ("[controllers.mpc]\nhorizon = 2.5", "wrong type"),
}


@pytest.mark.parametrize("case", sorted(CONFIGS))
def test_bad_config_files(capsys, tmp_path, case):
    text, word = CONFIGS[case]
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    out = tmp_path / "o"
    assert (
        main(["compare", "--config", str(cfg), "--out", str(out), "--controllers", "mpc,lqr"]) == 2
    )
    lines = _err(capsys)
    assert len(lines) == 1 and word in lines[0], lines
    assert not (out / "metrics.json").exists()


def test_missing_config_file(capsys, tmp_path):
    assert main(["compare", "--config", str(tmp_path / "none.toml"), "--out", str(tmp_path)]) == 2
    assert "does not exist" in _err(capsys)[0]


def test_bad_seed_is_a_one_line_argparse_error(capsys, tmp_path):
    assert main(["compare", "--seed", "-3", "--out", str(tmp_path)]) == 2
    lines = _err(capsys)
    assert len(lines) == 1 and "'-3'" in lines[0] and "--seed" in lines[0]


def test_unwritable_output(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["compare", "--controllers", "lqr", "--out", str(blocker / "sub")]) == 2
    assert "not writable" in _err(capsys)[0]


def test_console_script_prints_no_traceback(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "vaisdc_mj",
            "compare",
            "--controllers",
            "xx",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def _short_config(tmp_path):
    cfg = tmp_path / "short.toml"
    cfg.write_text('[scenario]\npreset = "runout"\nduration = 3.0\n')
    return cfg


def test_compare_writes_results(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(
        [
            "compare",
            "--config",
            str(_short_config(tmp_path)),
            "--controllers",
            "pid,lqr,mpc",
            "--out",
            str(out),
            "--seed",
            "5",
        ]
    )
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["controllers"]) == {"pid", "lqr", "mpc"}
    assert m["config"]["scenario"]["seed"] == 5 and m["config"]["scenario"]["duration"] == 3.0
    assert m["config"]["controller_settings"]["mpc"]["horizon"] == 10
    assert set(m["versions"]) >= {"numpy", "scipy", "osqp", "vaisdc_mj"}
    for fig in ("angle", "input", "position", "phase", "integrated_error", "disturbance"):
        assert (out / "figures" / f"{fig}.png").stat().st_size > 1000
    assert (out / "trajectories" / "mpc.npz").exists()
    t = json.loads((out / "timings.json").read_text())
    assert t["controllers"]["mpc"]["solve_time_median_us"] > 0
    assert "timings" not in json.dumps(m) and "solve_time" not in json.dumps(m)


def test_same_seed_gives_byte_identical_metrics(tmp_path):
    cfg = _short_config(tmp_path)
    outs = []
    for k in range(2):
        out = tmp_path / f"r{k}"
        args = [
            "compare",
            "--config",
            str(cfg),
            "--controllers",
            "pid,mpc,mpc-scipy",
            "--seed",
            "11",
        ]
        assert main([*args, "--out", str(out), "--no-figures"]) == 0
        outs.append((out / "metrics.json").read_bytes())
    assert outs[0] == outs[1]
    out = tmp_path / "r2"
    args = ["compare", "--config", str(cfg), "--controllers", "pid,mpc,mpc-scipy", "--seed", "12"]
    assert main([*args, "--out", str(out), "--no-figures"]) == 0
    assert (out / "metrics.json").read_bytes() != outs[0]


def test_list(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "mpc-literal" in out and "runout" in out


def test_compare_on_the_mujoco_plant(tmp_path):
    out = tmp_path / "mj"
    cfg = tmp_path / "short.toml"
    cfg.write_text('[scenario]\npreset = "runout"\nduration = 1.0\n[plant]\ndamping_ratio = 0.1\n')
    args = [
        "compare",
        "--plant",
        "mujoco",
        "--segments",
        "3",
        "--tissue",
        "contact",
        "--config",
        str(cfg),
    ]
    assert main([*args, "--controllers", "pid,lqr,mpc", "--out", str(out), "--no-figures"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["config"]["plant"] == "mujoco"
    assert m["plant"]["chain"]["segments"] == 3
    assert m["plant"]["chain"]["values"]["damping_ratio"] == 0.1
    assert m["plant"]["params"] == {"M": 1.0, "m": 0.1, "l": pytest.approx(0.5)}
    assert set(m["controllers"]) == {"pid", "lqr", "mpc"}


@pytest.mark.parametrize(
    "args, word",
    [
        (["--plant", "mujoco", "--tissue", "foam"], "plant.tissue"),
        (["--segments", "4"], "applies to --plant mujoco"),
        (["--plant", "mujoco", "--segments", "99"], "plant.segments"),
    ],
)
def test_bad_mujoco_options(capsys, tmp_path, args, word):
    assert main(["compare", *args, "--out", str(tmp_path / "o")]) == 2
    lines = _err(capsys)
    assert len(lines) == 1 and word in lines[0]


def test_evaluate_writes_returns_and_metrics(tmp_path, capsys):
    out = tmp_path / "ev"
    args = ["evaluate", "--task", "soft_tool/impulse_force", "--controller", "lqr"]
    args += ["--episodes", "2", "--seed", "3", "--time-limit", "1.0", "--out", str(out)]
    assert main(args) == 0
    res = json.loads((out / "evaluation.json").read_text())
    lqr = res["controllers"]["lqr"]
    assert res["episodes"] == 2 and {"mean", "median", "iqm", "iqm_ci95", "std", "min"} <= set(
        lqr["return"]
    )
    assert len(lqr["per_episode"]) == 2 and "energy" in lqr["per_episode"][0]["metrics"]
    assert "episode 2/2" in capsys.readouterr().err
    again = tmp_path / "ev2"
    assert main([*args[:-1], str(again)]) == 0
    assert (again / "evaluation.json").read_bytes() == (out / "evaluation.json").read_bytes()


@pytest.mark.parametrize(
    "args, word",
    [
        (["--task", "runout_force", "--controller", "mpc"], "DOMAIN/TASK"),
        (["--task", "soft_tool/x", "--controller", "mpc"], "unknown task"),
        (["--task", "soft_tool/runout_force", "--controller", "mpcc"], "unknown controller"),
        (
            ["--task", "soft_tool/runout_force", "--controller", "mpc", "--time-limit", "-1"],
            "time-limit",
        ),
        (["--task", "soft_tool/runout_force", "--controllers", "lqr,mpcc"], "'mpcc'"),
        (["--task", "soft_tool/runout_force", "--controllers", "lqr,lqr"], "distinct"),
        (["--task", "soft_tool/runout_force", "--controller", "lqr", "--episodes", "0"], "'0'"),
        (
            [
                "--task",
                "soft_tool/runout_force",
                "--controller",
                "lqr",
                "--scheduler",
                "127.0.0.1:1",
            ],
            "unreachable",
        ),
    ],
)
def test_bad_evaluate_arguments(capsys, tmp_path, args, word):
    assert main(["evaluate", *args, "--out", str(tmp_path / "o")]) == 2
    lines = _err(capsys)
    assert len(lines) == 1 and word in lines[0]
    assert not (tmp_path / "o" / "evaluation.json").exists()  # refused before any episode


def test_progress_off_a_terminal_is_a_few_plain_lines(capsys):
    from vaisdc_mj.cli.output import progress_bar as _bar

    step = _bar(100, "episodes")
    for k in range(100):
        step(f"episode {k}")
    lines = capsys.readouterr().err.strip().splitlines()
    assert 10 <= len(lines) <= 12  # the first, the last and every tenth
    assert lines[0].endswith("1/100 episodes: episode 0")
    assert "100/100 episodes (" in lines[-1] and "s left): episode 99" in lines[-1]
