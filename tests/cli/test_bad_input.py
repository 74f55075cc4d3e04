"""Bad input, as a class: one line, exit status 2, and the output location left as it was.

Each case runs in an empty working directory; ``OUT`` stands for an output path that
does not exist yet and must still not exist after the refusal (no provenance, no
directory), ``DM`` for a valid design-model file, ``BAD_DM`` for one written from the
case's ``dm`` edit, ``FILE`` for a file written from the case's ``text``.
"""

import json
import math
import re

import numpy as np
import pytest

from vaisdc_mj.cli import main
from vaisdc_mj.model.design import PaperDesignModel, TabulatedDesignModel
from vaisdc_mj.model.design_files import save_design_model

SWEEP_OK = '[sweep]\nmode = "grid"\n[base]\ncontroller = "lqr"\nscenario.duration = 0.2\n'


def _design_model(path, dt=0.02):
    forces = np.array([1.0, 2.0, 3.0])
    Ad, Bd = PaperDesignModel().discrete_batch(forces, dt)
    return save_design_model(TabulatedDesignModel(forces, Ad, Bd, dt, "identified"), path)


def _edit(doc, key, value):
    if key.startswith("meta"):
        doc["meta"] = value
    elif key == "Ad_huge":
        doc["Ad"][0][0][0] = 1e300
    else:
        doc[key] = value
    return doc


# (id, argv with placeholders, what the message must name, extra: text / dm edit)
CASES = [
    ("render-out-is-dir", ["render", "--segments", "1", "--out", "DIR"], "DIR", {}),
    ("render-fps-tiny", ["render", "--fps", "1e-9", "--out", "OUT/v.mp4"], "fps", {}),
    ("render-fps-nan", ["render", "--fps", "nan", "--out", "OUT/v.mp4"], "fps", {}),
    ("render-width", ["render", "--width", "-3", "--out", "OUT/v.mp4"], "width", {}),
    ("render-camera", ["render", "--camera", "nowhere", "--out", "OUT/v.mp4"], "nowhere", {}),
    ("render-out-suffix", ["render", "--out", "OUT/v.avi"], "v.avi", {}),
    (
        "check-video-fps0",
        ["check-video", "FILE", "--frames", "3", "--width", "8", "--height", "8", "--fps", "0"],
        "fps",
        {"text": "x"},
    ),
    (
        "check-video-fps-nan",
        ["check-video", "FILE", "--frames", "3", "--width", "8", "--height", "8", "--fps", "nan"],
        "fps",
        {"text": "x"},
    ),
    (
        "linearize-huge-force",
        ["linearize", "--segments", "2", "--forces", "1e9", "--out", "OUT"],
        "press actuator",
        {},
    ),
    (
        "linearize-nan-force",
        ["linearize", "--segments", "2", "--forces", "nan", "--out", "OUT"],
        "nan",
        {},
    ),
    (
        "toml-not-utf8",
        ["compare", "--config", "FILE", "--out", "OUT"],
        "UTF-8",
        {"bytes": b'[scenario]\npreset = "lin\xff\xfe"\n'},
    ),
    (
        "design-file-int",
        ["compare", "--config", "FILE", "--out", "OUT"],
        "design",
        {"text": "[design]\nfile = 5\n"},
    ),
    (
        "sweep-grid-scalar",
        ["sweep", "FILE", "--db", "OUT/s.sqlite"],
        "grid",
        {"text": '[sweep]\nmode = "grid"\ngrid = 5\n'},
    ),
    (
        "sweep-grid-not-a-table",
        ["sweep", "FILE", "--db", "OUT/s.sqlite"],
        "grid",
        {"text": 'grid = 5\n[sweep]\nmode = "grid"\n'},
    ),
    ("render-out-dir-named-mp4", ["render", "--out", "DIR.mp4"], "directory", {"dir": "DIR.mp4"}),
    (
        "sweep-random-nan",
        ["sweep", "FILE", "--db", "OUT/s.sqlite"],
        "nan",
        {
            "text": '[sweep]\nmode = "random"\nsamples = 2\n[random]\n"scenario.duration" = [nan, 1.0]\n'
        },
    ),
    (
        "sweep-random-reversed",
        ["sweep", "FILE", "--db", "OUT/s.sqlite"],
        "duration",
        {
            "text": '[sweep]\nmode = "random"\nsamples = 2\n[random]\n"scenario.duration" = [2.0, 1.0]\n'
        },
    ),
    ("gap-base-empty", ["gap", "--base", "", "--segments", "1", "--out", "OUT"], "base", {}),
    ("gap-preview-without-close", ["gap", "--preview", "10", "--out", "OUT"], "--close", {}),
    ("gap-preview-zero", ["gap", "--close", "--preview", "0", "--out", "OUT"], "'0'", {}),
    ("gap-preview-twice", ["gap", "--close", "--preview", "10,10", "--out", "OUT"], "twice", {}),
    ("sensing-noise-unknown", ["sensing", "--noise", "guessed", "--out", "OUT"], "guessed", {}),
    (
        "sensing-noise-identified-without-model",
        ["sensing", "--noise", "identified", "--out", "OUT"],
        "--design-model",
        {},
    ),
    (
        "sensing-noise-twice",
        ["sensing", "--noise", "assumed,assumed", "--out", "OUT"],
        "distinct",
        {},
    ),
    (
        "envelope-base",
        ["envelope", "--plant", "mujoco", "--base", "wobbly", "--out", "OUT"],
        "wobbly",
        {},
    ),
    (
        "gap-duplicate",
        ["gap", "--controllers", "lqr,lqr", "--segments", "1", "--out", "OUT"],
        "lqr",
        {},
    ),
    ("compare-duplicate", ["compare", "--controllers", "lqr,lqr", "--out", "OUT"], "lqr", {}),
    (
        "metric-negative",
        ["compare", "--config", "FILE", "--out", "OUT"],
        "settling",
        {"text": "[metrics]\nsettling_band = -0.01\n"},
    ),
    (
        "dm-meta-list",
        ["compare", "--design-model", "BAD_DM", "--controllers", "lqr", "--out", "OUT"],
        "meta",
        {"dm": ("meta", [1, 2])},
    ),
    (
        "dm-huge",
        ["compare", "--design-model", "BAD_DM", "--controllers", "lqr", "--out", "OUT"],
        "Ad",
        {"dm": ("Ad_huge", None)},
    ),
    (
        "dm-dt-inf",
        ["compare", "--design-model", "BAD_DM", "--controllers", "lqr", "--out", "OUT"],
        "dt",
        {"dm": ("dt", math.inf)},
    ),
    (
        "dm-umax-inf",
        ["compare", "--design-model", "BAD_DM", "--controllers", "lqr", "--out", "OUT"],
        "u_max",
        {"dm": ("u_max", math.inf)},
    ),
    (
        "dm-other-period",
        ["compare", "--design-model", "BAD_DM", "--controllers", "lqr", "--out", "OUT"],
        "dt",
        {"dm": ("dt", 0.01)},
    ),
    # A second corpus (2026-12-18), each once run before its command checked it:
    ("controllers-empty", ["compare", "--controllers", "", "--out", "OUT"], "controller", {}),
    (
        "controllers-trailing-comma",
        ["compare", "--controllers", "lqr,", "--out", "OUT"],
        "empty",
        {},
    ),
    ("gap-values-empty-entry", ["gap", "--segments", "1,,2", "--out", "OUT"], "empty", {}),
    ("out-empty", ["compare", "--out", ""], "path", {}),
    ("db-empty", ["sweep-report", "--db", "", "--out", "OUT"], "path", {}),
    (
        "dataset-duration-zero",
        ["make-dataset", "--duration", "0", "--out", "OUT"],
        "duration",
        {},
    ),
    (
        "dataset-duration-nan",
        ["make-dataset", "--duration", "nan", "--out", "OUT"],
        "duration",
        {},
    ),
    ("linearize-forces-empty", ["linearize", "--forces", "", "--out", "OUT"], "forces", {}),
    ("linearize-forces-twice", ["linearize", "--forces", "1,1", "--out", "OUT"], "twice", {}),
    (
        "claims-vae-missing",
        ["claims", "--vae", "missing.ckpt", "--out", "OUT"],
        "missing.ckpt",
        {},
    ),
    ("claims-vae-corrupt", ["claims", "--vae", "FILE", "--out", "OUT"], "FILE", {"text": "x"}),
    ("claims-mlp-alone", ["claims", "--mlp", "FILE", "--out", "OUT"], "--vae", {"text": "x"}),
    ("claims-data-alone", ["claims", "--data", "FILE", "--out", "OUT"], "--vae", {"text": "x"}),
    (
        "scenario-dt-tiny",
        ["compare", "--config", "FILE", "--out", "OUT"],
        "control periods",
        {"text": "[scenario]\ndt = 1e-9\n"},
    ),
    (
        "render-duration-past-the-run",
        ["render", "--duration", "1e9", "--out", "OUT/v.mp4"],
        "longer than the scenario",
        {},
    ),
    # A fourth (2026-12-18, later):
    (
        "gap-bases-twice",
        ["gap", "--base", "clamped,clamped", "--segments", "1", "--out", "OUT"],
        "twice",
        {},
    ),
    ("gap-segments-twice", ["gap", "--segments", "1,1", "--out", "OUT"], "twice", {}),
    (
        "linearize-grid-one",
        ["linearize", "--forces", "1,2", "--grid", "1", "--out", "OUT"],
        "grid",
        {},
    ),
    (
        "vertices-value-twice",
        ["identify", "--vertices", "bending_stiffness=0.2:0.2:0.3", "--out", "OUT"],
        "twice",
        {},
    ),
    (
        "evaluate-time-limit-huge",
        [
            "evaluate",
            "--task",
            "soft_tool/runout_force",
            "--controller",
            "lqr",
            "--episodes",
            "2",
            "--time-limit",
            "1e12",
            "--out",
            "OUT",
        ],
        "control periods",
        {},
    ),
    (
        "plant-timestep-not-a-divisor",
        ["compare", "--config", "FILE", "--out", "OUT"],
        "timestep",
        {"text": '[plant]\nkind = "mujoco"\ntimestep = 0.03\n'},
    ),
    (
        "evaluate-controllers-trailing-comma",
        [
            "evaluate",
            "--task",
            "soft_tool/runout_force",
            "--controllers",
            "lqr,",
            "--episodes",
            "2",
            "--out",
            "OUT",
        ],
        "lqr,",
        {},
    ),
    (
        "sensors-empty-entry",
        ["compare", "--controllers", "lqg", "--sensors", "encoder,,chord", "--out", "OUT"],
        "empty",
        {},
    ),
    ("tune-pid-out-is-dir", ["tune-pid", "--out", "DIR"], "DIR", {}),
    ("tune-pid-out-not-json", ["tune-pid", "--out", "OUT/t.txt"], "json", {}),
    ("db-is-dir", ["sweep-report", "--db", "DIR", "--out", "OUT"], "DIR", {}),
    ("db-is-text", ["sweep-report", "--db", "FILE", "--out", "OUT"], "FILE", {"text": "hello\n"}),
]

# A fifth corpus, the kinds of the fourth as classes: unbounded numbers, wrong types,
# nesting without end, and refusals that came after a first write.
_CMP = ["compare", "--config", "FILE", "--out", "OUT", "--controllers"]
_RANDOM_SWEEP = '[sweep]\nmode = "random"\nsamples = 1000000000000\n[random]\nseed = [0, 9]\n'
CASES += [
    (
        "mpc-horizon-huge",
        [*_CMP, "mpc"],
        "horizon",
        {"text": "[controllers.mpc]\nhorizon = 100000\n"},
    ),
    (
        "mpc-horizon-int64",
        [*_CMP, "mpc"],
        "horizon",
        {"text": "[controllers.mpc]\nhorizon = 9223372036854775807\n"},
    ),
    (
        "mpc-max-iter-huge",
        [*_CMP, "mpc-osqp"],
        "max_iter",
        {"text": "[controllers.mpc-osqp]\nmax_iter = 10000000000\n"},
    ),
    (
        "input-delay-huge",
        [*_CMP, "lqr"],
        "input_delay",
        {"text": "[scenario]\ninput_delay = 1000000000000\n"},
    ),
    (
        "sensor-delay-huge",
        [*_CMP, "lqg"],
        "delay",
        {"text": "[scenario.sensors.encoder]\ndelay = 1000000000000\n"},
    ),
    ("identify-grid-huge", ["identify", "--grid", "1000000000", "--out", "OUT"], "1000000000", {}),
    ("linearize-grid-huge", ["linearize", "--grid", "5001", "--out", "OUT"], "5001", {}),
    (
        "evaluate-episodes-huge",
        [
            "evaluate",
            "--task",
            "soft_tool/runout_force",
            "--controllers",
            "lqr",
            "--episodes",
            "1000000000000",
            "--out",
            "OUT",
        ],
        "1000000000000",
        {},
    ),
    ("envelope-iterations-huge", ["envelope", "--iterations", "1000", "--out", "OUT"], "1000", {}),
    (
        "sweep-samples-huge",
        ["sweep", "FILE", "--db", "OUT/s.sqlite"],
        "samples",
        {"text": _RANDOM_SWEEP},
    ),
    (
        "kalman-steady-string",
        [*_CMP, "lqg"],
        "steady",
        {"text": '[controllers.lqg.kalman]\nsteady = "yes"\n'},
    ),
    ("kalman-not-a-table", [*_CMP, "lqg"], "kalman", {"text": "[controllers.lqg]\nkalman = 5\n"}),
    (
        "sweep-not-a-table",
        ["sweep", "FILE", "--db", "OUT/s.sqlite"],
        "sweep",
        {"text": "sweep = 5\n"},
    ),
    (
        "sweep-base-not-a-table",
        ["sweep", "FILE", "--db", "OUT/s.sqlite"],
        "base",
        {"text": 'base = 3\n[sweep]\nmode = "grid"\n'},
    ),
    (
        "design-model-nested-without-end",
        ["compare", "--design-model", "FILE", "--out", "OUT"],
        "nested",
        {"text": '{"format": "vaisdc-mj-design-model", "a": ' + "[" * 50000 + "]" * 50000 + "}"},
    ),
    (
        "design-model-nested-deep",
        ["compare", "--design-model", "FILE", "--out", "OUT"],
        "nested",
        {"text": '{"format": "vaisdc-mj-design-model", "a": ' + "[" * 40 + "]" * 40 + "}"},
    ),
    (
        "config-nested-without-end",
        ["compare", "--config", "FILE", "--out", "OUT"],
        "nested",
        {"text": "a = " + "[" * 5000 + "]" * 5000 + "\n"},
    ),
    (
        "envelope-sensor-the-plant-lacks",
        ["envelope", "--plant", "paper", "--controllers", "lqg-strain", "--out", "OUT"],
        "base-moment",
        {},
    ),
    (
        "evaluate-time-limit-tiny",
        [
            "evaluate",
            "--task",
            "soft_tool/runout_force",
            "--controllers",
            "lqr",
            "--time-limit",
            "1e-9",
            "--out",
            "OUT",
        ],
        "time-limit",
        {},
    ),
    ("render-out-under-proc", ["render", "--segments", "1", "--out", "/proc/x/c.mp4"], "/proc", {}),
    (
        "sweep-scheduler-refuses",
        ["sweep", "FILE", "--db", "OUT/s.sqlite", "--scheduler", "127.0.0.1:9"],
        "127.0.0.1:9",
        {"text": SWEEP_OK + '[grid]\ncontroller = ["lqr"]\n'},
    ),
    (
        "envelope-duration-below-the-delay-search",
        ["envelope", "--duration", "0.5", "--out", "OUT"],
        "duration",
        {},
    ),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(case, tmp_path, monkeypatch, capsys):
    name, argv, named, extra = case
    monkeypatch.chdir(tmp_path)
    (tmp_path / "DIR").mkdir()
    if "dir" in extra:
        (tmp_path / extra["dir"]).mkdir()
    if "text" in extra:
        (tmp_path / "FILE").write_text(extra["text"])
    if "bytes" in extra:
        (tmp_path / "FILE").write_bytes(extra["bytes"])
    if "dm" in extra:
        _design_model(tmp_path / "DM.json")
        doc = json.loads((tmp_path / "DM.json").read_text())
        key, value = extra["dm"]
        (tmp_path / "BAD_DM").write_text(json.dumps(_edit(doc, key, value)))
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    lines = err.splitlines()
    # (the handler's errors: "vaisdc-mj: error:"; argparse's: "vaisdc-mj COMMAND: error:")
    assert len(lines) == 1 and re.match(r"vaisdc-mj( [a-z-]+)?: error: ", lines[0]), err
    assert "Traceback" not in err
    assert named.lower() in err.lower(), err
    after = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    assert after == before, f"wrote {sorted(set(after) - set(before))}"


def test_a_full_state_model_of_another_chain_is_refused_before_any_write(tmp_path, capsys):
    lin = tmp_path / "lin"
    assert (
        main(
            [
                "linearize",
                "--segments",
                "2",
                "--forces",
                "1,2",
                "--grid",
                "3",
                "--save-model",
                "--out",
                str(lin),
            ]
        )
        == 0
    )
    capsys.readouterr()
    fs = str(lin / "full_state_model.json")
    for cmd in (["compare", "--plant", "mujoco"], ["envelope", "--plant", "mujoco"]):
        out = tmp_path / cmd[0]
        argv = [*cmd, "--segments", "3", "--design-model", fs, "--controllers", "lqr"]
        assert main([*argv, "--out", str(out)]) == 2
        err = [x for x in capsys.readouterr().err.splitlines() if not x.startswith("[vaisdc")]
        assert len(err) == 1 and "states" in err[0], err
        assert not out.exists()


@pytest.mark.parametrize("where", ["trajectory", "json", "table"])
def test_a_full_disk_leaves_no_partial_file_and_names_the_path(
    tmp_path, monkeypatch, capsys, where
):
    import errno

    import vaisdc_mj.model.provenance as prov

    def full(*_a, **_k):
        raise OSError(errno.ENOSPC, "No space left on device")  # names no file, as ENOSPC does

    target = {"trajectory": "metrics.json", "json": "metrics.json", "table": "metrics.csv"}[where]
    if where == "trajectory":
        import vaisdc_mj.sim.simulation as sim

        real = sim.np.savez_compressed

        def half(fh, **arrays):  # some bytes out, then the disk is full
            fh.write(b"PK\x03\x04 half an archive")
            full()

        monkeypatch.setattr(sim.np, "savez_compressed", half)
        target = "trajectories/pid.npz"
    elif where == "json":
        from pathlib import Path

        real_write = Path.write_text

        def write_text(self, text, *a, **k):  # the metrics' bytes half out, then full
            if self.name == ".metrics.json.partial":
                real_write(self, text[:10])
                full()
            return real_write(self, text, *a, **k)

        monkeypatch.setattr(Path, "write_text", write_text)
    else:
        monkeypatch.setattr(
            prov,
            "_atomic_bytes",
            lambda path, data: prov.write_atomic(
                path, lambda tmp: (tmp.write_bytes(data[:3]), full())
            ),
        )
    out = tmp_path / "o"
    rc = main(["compare", "--controllers", "pid", "--no-figures", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    err = [x for x in err if not x.startswith("[vaisdc-mj]")]
    assert rc == 1 and len(err) == 1 and "No space left" in err[0], err
    assert target.split("/")[-1] in err[0], err
    assert not [p for p in out.rglob("*") if p.name.endswith((".partial", ".tmp"))]
    if where == "trajectory":
        assert not (out / "trajectories" / "pid.npz").exists() and real
