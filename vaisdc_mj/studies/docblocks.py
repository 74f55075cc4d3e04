"""The docs' tables, each rendered from its JSON (the renderers of `docgen`'s blocks).

A renderer takes the JSON document its block names (a main job's, a bench's or a study's,
as `vaisdc_mj.studies.docgen.collect` took it in; several joined with ``+`` arrive as
``parts``) and returns the block's Markdown, stamped with the command, commit and MuJoCo
version that made it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["BLOCKS", "BENCH_BLOCKS"]


def _stamp(data: dict[str, Any], command: str) -> str:
    code = data.get("code") or {}
    commit = str(code.get("commit") or "unknown")[:7] + (" (dirty)" if code.get("dirty") else "")
    mujoco = (data.get("versions") or {}).get("mujoco", "?")
    return f"(`{command}`, commit {commit}, MuJoCo {mujoco}; regenerate: `make docs`.)"


def _replayed(lq: dict[str, Any], mp: dict[str, Any]) -> str:
    # The replay's rate and the loop over it, "n/a" for a record from before the replay.
    if "replay_steps_per_s" not in lq:
        return "n/a | n/a"
    return (
        f"{lq['replay_steps_per_s']:,.0f} / {mp['replay_steps_per_s']:,.0f} | "
        f"{lq['over_replay']:.2f}x / {mp['over_replay']:.2f}x"
    )


def _bench_sim_notes(data: dict[str, Any]) -> list[str]:
    # The bench sim table's targets, its closed loops against their replays, the elastic rung.
    met, tg = data.get("met", {}), data.get("targets", {})
    best = max(
        (
            r["closed_loop"]["mpc"]["real_time_factor"]
            for r in data["results"].values()
            if r["segments"] == 10 and r["tissue"] == "axial"
        ),
        default=None,
    )
    words = {True: "met", False: "not met", None: "not judged"}
    rows = [
        "",
        f"Targets: the default physics' closed loop at least "
        f"{tg.get('rtf_default_physics_n10_min', 10):g}x faster than real time at N = 10 (the "
        f"slower of LQR and MPC): {data.get('rtf_default_physics_n10') or 0:.1f}x, "
        f"**{words[met.get('rtf_default_physics_n10_min')]}**; MPC at "
        f"{tg.get('rtf_mpc_contact_n10_min', 200):g}x over any preset at N = 10: "
        f"{best or 0:.1f}x, **{words[met.get('rtf_mpc_contact_n10_min')]}**.",
    ]
    ob = data.get("closed_loop_over_replay")
    if ob:
        same = all(
            loop.get("replay_identical", False)
            for r in data["results"].values()
            for loop in r["closed_loop"].values()
        )
        rows += [
            "",
            "The closed loop against its own run's physics replayed in one rollout call (the "
            "same per-step inputs from the same start; every replay ends in the loop's state "
            f"bit for bit: **{'yes' if same else 'no'}**): {ob['best']:.2f}x to "
            f"{ob['worst']:.2f}x ({ob['worst_row']}); goal at most {ob['goal_max']:g}x: "
            f"**{'met' if ob['met'] else 'not met'}**.",
        ]
    el = data.get("elastic_over_fixed")
    if el:
        r = el["ratios"]
        rows += [
            "",
            f"The elastic rung's physics against the fixed rung's (fixed's steps/s over "
            f"elastic's): bare {r['bare_mj_step']:.2f}, LQR {r['lqr']:.2f}, MPC {r['mpc']:.2f}; "
            f"goal at most {el['goal_max']:g}: **{'met' if el['met'] else 'not met'}**.",
        ]
    return rows


def _bench_sim(data: dict[str, Any]) -> str:
    # The closed loop against bare physics per chain and rung, from one `bench sim` run.
    head = (
        "chain",
        "rung",
        "integrator, step",
        "bare `mj_step`/s",
        "closed loop LQR / MPC, physics steps/s",
        "over bare, LQR / MPC",
        "its run's physics in one call, steps/s, LQR / MPC",
        "over it, LQR / MPC",
        "real-time factor, LQR / MPC",
        "completed",
    )
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key in sorted(data["results"], key=lambda k: (data["results"][k]["segments"], k)):
        r = data["results"][key]
        lq, mp = r["closed_loop"]["lqr"], r["closed_loop"]["mpc"]
        integ = r["integrator"].removeprefix("mjINT_").lower()
        rows.append(
            f"| N = {r['segments']} ({key}) | {r['tissue']} | "
            f"{integ}, {1e3 * r['timestep']:g} ms | "
            f"{r['bare_mj_step_per_s']:,.0f} | {lq['physics_steps_per_s']:,.0f} / "
            f"{mp['physics_steps_per_s']:,.0f} | {lq['over_bare_mj_step']:.2f}x / "
            f"{mp['over_bare_mj_step']:.2f}x | {_replayed(lq, mp)} | "
            f"{lq['real_time_factor']:.1f}x / "
            f"{mp['real_time_factor']:.1f}x | "
            f"{'yes' if lq['completed'] and mp['completed'] else 'no'} |"
        )
    rows += _bench_sim_notes(data)
    return "\n".join(rows + ["", _stamp(data, "vaisdc-mj bench sim")])


def _gap_rungs(data: dict[str, Any]) -> str:
    # The main job's closure per rung at N = 10 (runout), clamped base.
    rows = [
        "| controller | rung | design | IAE | gap closed | contact | felt - f rms (N) | stable |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in data["rows"]:
        v = r["variant"]
        if v.get("base") != "clamped" or "error" in r:
            continue
        contact = (
            "n/a"
            if r["contact_kept"] is None
            else ("kept" if r["contact_kept"] else f"{r['contact_fraction']:.0%}")
        )
        closed = "" if r["gap_closed"] is None else f"{r['gap_closed']:.1%}"
        felt = r.get("felt_force_rms_error")
        rows.append(
            f"| {r['controller'].upper()} | {v['tissue']} | {r['design']} | "
            f"{r['iae_mujoco']:.4g} | "
            f"{closed} | {contact} | {'n/a' if felt is None else format(felt, '.3g')} | "
            f"{'yes' if r['stable'] else 'no'} |"
        )
    ref = {r["iae_paper_plant"] for r in data["rows"] if "iae_paper_plant" in r}
    note = f"Paper plant IAE {min(ref):.4g}. " if ref else ""
    return "\n".join(rows + ["", note + _stamp(data, "vaisdc-mj report, gap stage")])


#: The claims table's rows: each claim's label, in the paper's order.
_CLAIM_LABELS = {
    "convergence": "convergence time -50%",
    "deformation_error": "deformation error (IAE) -75%",
    "energy": "input energy <= 1/6",
    "smoothness": "smoother input (TV ratio < 1)",
}


def _claims(data: dict[str, Any]) -> str:
    # The paper's headline claims, MPC against each PID on both scenarios (the main job).
    cols = [(sc, base) for sc in ("linear", "runout") for base in ("pid-literal", "pid")]
    got = {(r["claim"], r["scenario"], r["baseline"]): r for r in data["claims"]}
    rows = [
        "| claim (paper) | linear, vs paper-literal PID | linear, vs fair PID | "
        "runout, vs literal | runout, vs fair |",
        "|---|---|---|---|---|",
    ]
    for cid, label in _CLAIM_LABELS.items():
        cells = []
        for sc, base in cols:
            r = got[cid, sc, base]
            v = r["measured"]
            if v is None:
                cells.append(f"n/a: {r['verdict']}")
                continue
            text = f"{-100 * v:+.1f}%" if r["kind"] == "reduction" else f"{v:.2g}"
            cells.append(("<= " if r.get("bound") == "lower" else "") + f"{text}: {r['verdict']}")
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(rows + ["", _stamp(data, "vaisdc-mj report, claims stage")])


def _bench_eval(data: dict[str, Any]) -> str:
    # Batched evaluation against one at a time and against its physics floor, per controller.
    res, tg, met = data["results"], data.get("targets", {}), data.get("met", {})
    words = {True: "met", False: "not met", None: "not judged"}
    rows = [
        "| | one at a time | batched | batched over one at a time (rounds) | "
        "batched over its physics floor (rounds) |",
        "|---|---|---|---|---|",
    ]
    for name, label in (("lqr", "LQR"), ("mpc", "MPC (DAQP)")):
        r = res[name]
        rounds = ", ".join(f"{x:.2f}" for x in r["round_ratios"])
        floor = ", ".join(f"{x:.2f}" for x in r["round_batch_over_floor"])
        rows.append(
            f"| {label}, N = 10 chain, {r['episodes']} episodes | "
            f"{r['single_episodes_per_s']:.2f} episodes/s | "
            f"{r['batch_episodes_per_s']:.2f} episodes/s, {r['episodes']} in "
            f"{r['batch_wall_s']:.0f} s | {data['ratios'][name + '_batch_over_single']:.2f}x "
            f"({rounds}) | {data['ratios'][name + '_batch_over_physics_floor']:.2f}x ({floor}); "
            f"floor {r['physics_floor_s']:.1f} s |"
        )
    su = res.get("suite")
    if su:
        rows.append(
            f"| suite, {' + '.join(c.upper() for c in su['controllers'])}, "
            f"{len(su['controllers'])} x {su['episodes_per_controller']} episodes, "
            f"{su['workers']} workers | {su['one_at_a_time_episodes_per_s']:.2f} episodes/s | "
            f"{su['batched_episodes_per_s']:.1f} episodes/s, "
            f"{len(su['controllers']) * su['episodes_per_controller']} in "
            f"{su['batched_wall_s']:.1f} s | "
            f"{data['ratios']['suite_batched_over_one_at_a_time']:.2f}x | |"
        )
    same = all(res[n]["identical_to_single"] for n in ("lqr", "mpc"))
    goal = tg.get("batch_over_floor_max", 1.2)
    worst = {n: max(res[n]["round_batch_over_floor"]) for n in ("lqr", "mpc")}
    rows += [
        "",
        "Targets: batched over one at a time at least "
        f"{tg.get('batch_over_single_rate_min', 1.8):g}x: "
        f"**{words[met.get('batch_over_single_rate_min')]}**; batched within {goal:g}x of "
        f"its physics floor in every round: LQR's worst round {worst['lqr']:.2f}x, "
        f"**{words[worst['lqr'] <= goal]}**, MPC's {worst['mpc']:.2f}x, "
        f"**{words[worst['mpc'] <= goal]}**; 1000 episodes in "
        f"{tg.get('eval_1000_episodes_max_s', 60):g} s: "
        f"**{words[met.get('eval_1000_episodes_max_s')]}**; the suite's "
        f"{tg.get('suite_3x200_episodes_max_s', 60):g} s: "
        f"**{words[met.get('suite_3x200_episodes_max_s')]}**. Every batched episode equals "
        f"its one-at-a-time run: **{'yes' if same else 'no'}**.",
    ]
    return "\n".join(rows + ["", _stamp(data, "vaisdc-mj bench eval")])


def _randomized(data: dict[str, Any]) -> str:
    # The main job's randomised task: the report's own table, from its record.
    from vaisdc_mj.studies.report import randomized_markdown

    return randomized_markdown(data).rstrip() + "\n\n" + _stamp(data, "vaisdc-mj report")


def _transfer(data: dict[str, Any]) -> str:
    # The main job's transfer matrix (runout): the study's own Markdown, from its record.
    from vaisdc_mj.studies.analyses.transfer import transfer_markdown

    command = data.get("command", "vaisdc-mj report")  # (a gap study's, or the main job's)
    return transfer_markdown(data).rstrip() + "\n\n" + _stamp(data, command)


def _by_segments(data: dict[str, Any]) -> tuple[list[int], dict[tuple[str, str, int], dict]]:
    # A `gap --close` run's clamped axial rows by (controller, design, N), and its Ns.
    rows = {}
    for r in data["rows"]:
        v = r["variant"]
        if "error" in r or v.get("base") != "clamped" or v.get("tissue") != "axial":
            continue
        rows[r["controller"], r["design"], int(v["segments"])] = r
    return sorted({n for _, _, n in rows}), rows


def _gap_others(data: dict[str, Any]) -> str:
    # The main job's other variants (not clamped axial): the redesigned LQR against the
    # oracle, with the model's share of what is left against the paper plant; its two
    # sources are the runout's and the ramp's gap files (``gap_runout.json+gap_linear.json``).
    rows = {sc: data["parts"][f"gap_{sc}.json"]["rows"] for sc in ("runout", "linear")}
    variants: dict[str, dict[str, dict]] = {}
    for sc, rs in rows.items():
        for r in rs:
            v = r["variant"]
            if "error" in r or r["controller"] != "lqr" or r["design"] != "identified":
                continue
            if v.get("base") == "clamped" and v.get("tissue") == "axial":
                continue
            name = f"{v['base']} base, {v['tissue']} rung"
            variants.setdefault(name, {})[sc] = r
    out = [
        "| redesigned LQR: IAE / oracle IAE (the model's share of what is left) | runout | "
        "linear |",
        "|---|---|---|",
    ]
    for name, per in variants.items():
        cells = []
        for sc in ("runout", "linear"):
            r = per.get(sc)
            o = (r or {}).get("oracle") or {}
            if r is None or o.get("iae") is None:
                cells.append("n/a")
                continue
            pair = f"{r['iae_mujoco']:.4g} / {o['iae']:.4g}"
            if o.get("contact_kept") is False:
                cells.append(f"{pair} (no split: the oracle loses contact)")
                continue
            left = r["iae_mujoco"] - r["iae_paper_plant"]
            share = (r["iae_mujoco"] - o["iae"]) / left if left else None
            cells.append(pair + ("" if share is None else f" ({share:+.0%})"))
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(out + ["", _stamp(data, "vaisdc-mj report, gap stage")])


def _gap_segments(data: dict[str, Any]) -> str:
    # The gap and its closure against N (clamped base, axial rung), one scenario.
    ns, rows = _by_segments(data)
    head = f"| {data['scenario']}, clamped base | " + " | ".join(
        f"N = {n}" if i == 0 else str(n) for i, n in enumerate(ns)
    )
    out = [head + " |", "|---|" + "---|" * len(ns)]
    for c in ("lqr", "mpc"):
        if not any((c, "paper", n) in rows for n in ns):
            continue
        paper = [rows.get((c, "paper", n)) for n in ns]
        red = [rows.get((c, "identified", n)) for n in ns]
        out.append(
            f"| {c.upper()}, paper-designed IAE | "
            + " | ".join("" if r is None else f"{r['iae_mujoco']:.4g}" for r in paper)
            + " |"
        )
        cells = []
        for r in red:
            if r is None:
                cells.append("")
                continue
            closed = "" if r["gap_closed"] is None else f" ({r['gap_closed']:.1%})"
            cells.append(f"{r['iae_mujoco']:.4g}{closed}" + ("" if r["stable"] else ", unstable"))
        out.append(f"| {c.upper()}, redesigned IAE (gap closed) | " + " | ".join(cells) + " |")
    ref = {r["iae_paper_plant"] for r in data["rows"] if "iae_paper_plant" in r}
    note = f"Paper plant IAE {min(ref):.4g}. " if ref else ""
    return "\n".join(out + ["", note + _stamp(data, data["command"])])


def _gap_oracle(data: dict[str, Any]) -> str:
    # The redesigned LQR against the oracle per N, and the share of the gap left to it.
    ns, rows = _by_segments(data)
    head = f"| {data['scenario']}, clamped, axial | " + " | ".join(
        f"N = {n}" if i == 0 else str(n) for i, n in enumerate(ns)
    )
    pair, left = [], []
    for n in ns:
        r = rows.get(("lqr", "identified", n))
        o = (r or {}).get("oracle") or {}
        if r is None or o.get("iae") is None:
            pair.append("n/a")
            left.append("n/a")
            continue
        pair.append(f"{r['iae_mujoco']:.4g} / {o['iae']:.4g}")
        rem = r.get("remaining_against_oracle")
        left.append("n/a" if rem is None else f"{rem:.1%}")
    out = [
        head + " |",
        "|---|" + "---|" * len(ns),
        "| redesigned LQR / oracle IAE | " + " | ".join(pair) + " |",
        "| remaining against the oracle | " + " | ".join(left) + " |",
    ]
    return "\n".join(out + ["", _stamp(data, data["command"])])


def _poles(pairs: list[list[float]]) -> str:
    # The two dominant poles: a complex pair, a +- pair, or two reals.
    (a, ai), (b, bi) = pairs[:2]
    if ai != 0.0 and abs(a - b) < 1e-12 and abs(ai + bi) < 1e-12:
        return f"{a:.3g} +- {abs(ai):.3g}j"
    if abs(a + b) < 1e-9 * max(abs(a), 1.0):
        return f"+-{abs(a):.3g}"
    return f"{a:+.3g}, {b:+.3g}"


def _linearize(data: dict[str, Any]) -> str:
    # Why the paper-designed controllers fail on the clamped chain: poles, gains, loops.
    rows = [
        "| f (N) | dominant poles, MuJoCo (1/s) | paper | d theta / d F, MuJoCo (rad/N) | "
        "paper | paper LQR closed loop, spectral radius at the control period: MuJoCo / "
        "paper |",
        "|---|---|---|---|---|---|",
    ]
    for f in data["forces"]:
        p, lq = f["paper"], f["closed_loop"]["lqr"]
        rows.append(
            f"| {f['force']:g} | {_poles(f['dominant_poles'])} | {_poles(p['dominant_poles'])} | "
            f"{f['static_gain_theta_per_F']:+.3g} | {p['static_gain_theta_per_F']:+.3g} | "
            f"{lq['mujoco_spectral_radius']:.4g} / {lq['paper_spectral_radius']:.4g} |"
        )
    pl = data["config"]["plant"]
    forces = ",".join(f"{x:g}" for x in data["config"]["forces"])
    command = (
        f"vaisdc-mj linearize --segments {pl['segments']} --base {pl['base']} --forces {forces}"
    )
    note = f"Buckling onset (the base free): {data['buckling_onset']:.4g} N. "
    return "\n".join(rows + ["", note + _stamp(data, command)])


def _orders(data: dict[str, Any]) -> str:
    # identify's order search per rung: the worst holdout residual and the unsteerable
    # unstable modes, order by order (sources: one order file per rung, joined by '+').
    parts = sorted(data["parts"].values(), key=lambda d: d["tissue"] != "axial")
    head, rule = "| order |", "|---|"
    for d in parts:
        head += f" {d['tissue']} rung | {d['tissue']}: unstable modes no input reaches |"
        rule += "---|---|"
    out = [head, rule]
    for order in parts[0]["orders"]:
        kind = (
            "structured"
            if order == 4
            else f"{(order + 1) // 3} lag" + ("s" if (order + 1) // 3 > 1 else "")
        )
        cells = []
        for d in parts:
            worst = d["worst"].get(str(order))
            at = d["unsteerable_at"].get(str(order)) or []
            chosen = " (chosen)" if d["chosen"] == order else ""
            cells.append("n/a" if worst is None else f"{worst:.3g}{chosen}")
            cells.append(", ".join(f"{f:g}" for f in at) + " N" if at else "-")
        out.append(f"| {order} ({kind}) | " + " | ".join(cells) + " |")
    segs = parts[0]["plant"].get("segments")
    command = f"vaisdc-mj identify --segments {segs} [--tissue fixed] --order auto"
    return "\n".join(out + ["", _stamp(parts[0], command)])


def _envelope(data: dict[str, Any]) -> str:
    # The stability envelopes: the study's own table, without its heading.
    from vaisdc_mj.studies.analyses.envelope import envelope_markdown

    cfg, env = data["config"], data["envelopes"]
    ordered = {c: env[c] for c in cfg["controllers"] if c in env}  # (the command's order)
    md = envelope_markdown(ordered, data["plant"]).strip().split("\n")
    table = [ln for ln in md if ln.startswith("|")]
    names = ",".join(cfg["controllers"])
    command = f"vaisdc-mj envelope --controllers {names} --plant {cfg['plant']}"
    ps = cfg.get("plant_settings") or {}
    if cfg["plant"] == "mujoco":
        command += f" --segments {ps.get('segments')} --base {ps.get('base')}"
    if cfg.get("design_model"):
        command += " --design-model (identify's model)"
    if cfg.get("seeds"):
        command += f" --seeds {cfg['seeds']}"
    return "\n".join(table + ["", _stamp(data, command)])


def _order_closure(data: dict[str, Any]) -> str:
    # The closure with each model order: the redesigned LQR's IAE per scenario and rung
    # against the oracle's; "no design" where the order's model gives none (its error).
    cells: dict[tuple[str, str], dict[str, str]] = {}
    oracle: dict[tuple[str, str], float] = {}
    orders = []
    for doc in data["parts"].values():
        order = doc["order"]
        if order not in orders:
            orders.append(order)
        for r in doc["rows"]:
            if r["controller"] != "lqr":
                continue
            key = (doc["scenario"], r["variant"]["tissue"])
            if "error" in r:
                why = "no stabilising Riccati solution" in r["error"]
                text = "no design" + (" (no stabilising Riccati solution)" if why else "")
                cells.setdefault(key, {})[order] = text
            elif r["design"] == "identified":
                cells.setdefault(key, {})[order] = r["iae_mujoco"]
                if (r.get("oracle") or {}).get("iae") is not None:
                    oracle[key] = r["oracle"]["iae"]
    orders.sort(key=int)
    out = [
        "| scenario, rung | " + " | ".join(f"order {o}" for o in orders) + " | oracle |",
        "|---|" + "---|" * (len(orders) + 1),
    ]
    for key in sorted(cells):
        got = cells[key]
        iaes = [v for v in got.values() if isinstance(v, float)]
        best = min(iaes) if iaes else None
        row = []
        for o in orders:
            v = got.get(o, "n/a")
            if isinstance(v, float):
                v = f"**{v:.4g}**" if v == best else f"{v:.4g}"
            row.append(v)
        o_iae = oracle.get(key)
        row.append("n/a" if o_iae is None else f"{o_iae:.4g}")
        out.append(f"| {key[0]}, {key[1]} | " + " | ".join(row) + " |")
    first = next(iter(data["parts"].values()))
    command = first["command"].rsplit(" --order", 1)[0] + " --order N"
    return "\n".join(out + ["", _stamp(data, command.replace(first["scenario"], "S"))])


def _sensing(data: dict[str, Any]) -> str:
    # The estimation gap per design and sensor set (the study's IAE columns).
    from vaisdc_mj.sim.stats import iqm_text

    out = [
        "| design | sensing | IAE IQM [95% CI] | over full state | unstable |",
        "|---|---|---|---|---|",
    ]
    for r in data["rows"]:
        cell = f"failed ({r['failed']})" if r["iae"] is None else iqm_text(r["iae"])
        over = r.get("over_full_state")
        out.append(
            f"| {r['design']} | {r['sensing']} | {cell} | "
            f"{'' if over is None else format(over, '.3f')} | {r['unstable']} of {r['runs']} |"
        )
    cfg = data.get("config") or {}
    command = (
        f"vaisdc-mj sensing --segments {(cfg.get('plant') or {}).get('segments')} "
        "--design-model (identify's model)"
        + (" --oracle (linearize --save-model's)" if cfg.get("oracle") else "")
    )
    return "\n".join(out + ["", _stamp(data, command)])


def _filter_consistency(data: dict[str, Any]) -> str:
    # Is the redesigned LQG's filter consistent on the plant, with the noise assumed and
    # with the noise identified per sensor set (the main job's sensing stage)?
    got: dict[str, dict[str, dict]] = {}
    for r in data["rows"]:
        if r["design"] == "redesigned" and not r["sensing"].startswith("full"):
            got.setdefault(r["sensing"], {})[r.get("noise") or "assumed"] = r
    fitted = {
        ", ".join(f["sensors"]): f for f in data.get("identified_noise", {}).get("redesigned", [])
    }

    def worst(c: dict | None) -> str:
        return "n/a" if not c else f"{max(c['lag1_autocorrelation'], key=abs):+.3f}"

    out = [
        "| redesigned LQG | NIS mean, assumed [band] | identified (q, r) | lag-1 worst, assumed "
        "/ identified |",
        "|---|---|---|---|",
    ]
    for sensing, by in got.items():
        a = (by.get("assumed") or {}).get("consistency")
        i = (by.get("identified") or {}).get("consistency")
        f = fitted.get(sensing)
        band = "" if not a else "[{:.3g}, {:.3g}]".format(*a["nis_mean_band95"])
        cell_a = "n/a" if not a else f"{a['nis_mean']:.3g} {band}"
        cell_i = (
            "n/a"
            if not i
            else f"{i['nis_mean']:.3g}" + (f" ({f['q']:.3g}, {f['r']:.3g})" if f else "")
        )
        out.append(f"| {sensing} | {cell_a} | {cell_i} | {worst(a)} / {worst(i)} |")
    return "\n".join(out + ["", _stamp(data, "vaisdc-mj report, sensing stage")])


def _filters(data: dict[str, Any]) -> str:
    # The estimating controllers' IAE on the paper plant without and with sensor noise and
    # on the clamped chain designed on its identified model (three `compare` runs).
    docs = list(data["parts"].values())
    heads, noise = [], []
    for d in docs:
        cfg = d["config"]
        sc = cfg.get("scenario") or {}
        noise.append(list(sc.get("sensor_noise") or [0.0] * 4))
        if cfg.get("plant") == "mujoco":
            n = (cfg.get("plant_settings") or {}).get("segments")
            heads.append(f"N = {n} clamped chain, identified model, no noise")
        elif any(sc.get("sensor_noise") or []):
            e, c = sc["sensor_noise"][:2]
            heads.append(
                f"paper plant, noise (encoder {e:g} m, chord {c:g} rad, seed {sc['seed']})"
            )
        else:
            heads.append("paper plant, no noise")
    label = {
        "lqr": "lqr (full state)",
        "lqg": "lqg (encoder, chord)",
        "lqg-encoder": "lqg-encoder",
        "mpc-kf": "mpc-kf (encoder, chord)",
    }
    out = ["| controller | " + " | ".join(heads) + " |", "|---|" + "---|" * len(docs)]
    for c in docs[0]["config"]["controllers"]:
        cells = []
        for d, std in zip(docs, noise, strict=True):
            m = d["controllers"][c]
            cell = f"{m['iae']:.4g}"
            if any(std) and c == "lqr" and not any(std[2:]):  # (the full state's rates)
                cell += " (its rates noise-free)"
            if any(std) and c == "lqg-encoder" and "lqg" in d["controllers"]:
                tv = d["controllers"]["lqg"]["input_tv"]
                cell += f" (input TV {m['input_tv']:.0f} N against {tv:.0f})"
            cells.append(cell)
        out.append(f"| {label.get(c, c)} | " + " | ".join(cells) + " |")
    return "\n".join(out + ["", _stamp(docs[0], "vaisdc-mj compare --scenario runout")])


#: The sensor-model table's rows: a label and the sensor model(s) of its runs (the
#: ``compare`` files' suffixes; two runs share a row as "a / b").
_SENSOR_ROWS = (
    ("none", ("",)),
    ("base moment 1 period late (20 ms)", ("_base-moment-delay1",)),
    ("base moment 2 periods late (40 ms)", ("_base-moment-delay2",)),
    (
        "base moment at 25 Hz / 12.5 Hz (held; the filter corrects with fresh samples only)",
        ("_base-moment-rate_hz25", "_base-moment-rate_hz12.5"),
    ),
    (
        "base moment quantised to 1 / 10 mN m",
        ("_base-moment-quantum0.001", "_base-moment-quantum0.01"),
    ),
    ("base moment biased by 10 mN m", ("_base-moment-bias0.01",)),
    ("base moment noise 10 mN m", ("_base-moment-std0.01",)),
    ("encoder 3 periods late / at 12.5 Hz", ("_encoder-delay3", "_encoder-rate_hz12.5")),
)


def _sensor_models(data: dict[str, Any]) -> str:
    # The LQG reading the encoder and the base moment, one sensor model at a time.
    runs = {}
    for name, doc in data["parts"].items():
        suffix = name.removeprefix("compare_mujoco_N10_lqg-encoder.base-moment")
        suffix = suffix.removesuffix(".json")
        runs[suffix] = doc["controllers"]["lqg"]
    out = ["| sensor model | IAE | settling | stable |", "|---|---|---|---|"]
    for label, keys in _SENSOR_ROWS:
        got = [runs.get(k) for k in keys]
        if any(g is None for g in got):
            out.append(f"| {label} | n/a | n/a | n/a |")
            continue
        iae = " / ".join(f"{g['iae']:.4g}" for g in got)
        settle = [
            "never" if g["settling_time"] is None else f"{g['settling_time']:.2f}" for g in got
        ]
        unit = "" if all(x == "never" for x in settle) else " s"
        settling = (settle[0] if len(set(settle)) == 1 else " / ".join(settle)) + unit
        stable = "yes" if all(g["stable"] for g in got) else "**no**"
        out.append(f"| {label} | {iae} | {settling} | {stable} |")
    first = next(iter(data["parts"].values()))
    command = (
        "vaisdc-mj compare --config examples/sensor_models/NAME.toml --plant mujoco "
        "--segments 10 --controllers lqg --sensors encoder,base-moment --design-model "
        "(identify's model)"
    )
    return "\n".join(out + ["", _stamp(first, command)])


def _vae_claims(data: dict[str, Any]) -> str:
    # The VAE-MPC variants against the MPC on both scenarios (the main job's claims stage),
    # and the decoder's at-bound prediction (the paper's Table 2).
    vae = data["vae"]
    by: dict[str, dict[str, dict]] = {}
    for c in vae["claims"]:
        by.setdefault(c["variant"], {})[c["scenario"]] = c

    def pair(v: dict[str, dict], key: str, fmt: str = ".3f") -> str:
        got = [v.get(sc, {}).get(key) for sc in ("linear", "runout")]
        return " / ".join("n/a" if g is None else format(g, fmt) for g in got)

    def holding(c: dict | None) -> str:
        if c is None:
            return "n/a"
        ok = [k for k in ("energy", "accuracy", "computation") if c[f"{k}_verdict"] == "holds"]
        return ", ".join(ok) or "none"

    out = [
        "| variant (linear / runout) | energy / MPC | IAE / MPC | step time / MPC shifted | "
        "iterations / MPC cold | the paper's claims that hold |",
        "|---|---|---|---|---|---|",
    ]
    for name, v in by.items():
        its = pair(v, "iterations_ratio_vs_cold", ".2f")
        if all(v.get(sc, {}).get("iterations_ratio_vs_cold") == 0 for sc in v):
            its = "no QP"
        claims = " / ".join(holding(v.get(sc)) for sc in ("linear", "runout"))
        out.append(
            f"| {name} | {pair(v, 'energy_ratio')} | {pair(v, 'iae_ratio')} | "
            f"{pair(v, 'step_time_ratio_vs_shifted', '.2f')} | {its} | {claims} |"
        )
    t2 = vae.get("table2") or {}
    if t2:
        mlp = t2.get("mlp") or {}
        out += [
            "",
            f"The decoder's at-bound prediction per input on the validation set ({t2['steps']} "
            f"steps; the paper's Table 2): accuracy {t2['accuracy']:.3f}, precision "
            f"{t2['precision']:.3f}, recall {t2['recall']:.3f}, RMSE {t2['rmse']:.3g} N, "
            f"R^2 {t2['r2']:.3f}"
            + (
                f"; the MLP: accuracy {mlp['accuracy']:.3f}, precision {mlp['precision']:.3f}, "
                f"recall {mlp['recall']:.3f}, RMSE {mlp['rmse']:.3g} N, R^2 {mlp['r2']:.3f}"
                if mlp
                else ""
            )
            + ".",
        ]
    return "\n".join(out + ["", _stamp(data, "vaisdc-mj report, claims stage")])


#: The MPC bench's rows: its result key, the row's label, and whether it has iterations.
_MPC_ROWS = (
    (
        "daqp_mpc",
        "**DAQP** (active set), condensed QP, warm from the previous working set (**default**)",
    ),
    ("daqp_mpc_none", "DAQP, cold start every step"),
    ("daqp_mpc_shifted", "DAQP, warm from the shifted previous plan"),
    ("daqp_floor", "DAQP's bare solve (data written)"),
    ("osqp_mpc", "OSQP (ADMM), condensed QP, warm from the previous solution"),
    ("osqp_floor", "OSQP's bare solve, started at the solution"),
    ("osqp_mpc_sparse", "OSQP, sparse QP (states as variables)"),
    ("lqr", "LQR"),
    ("mpc_measured", "MPC on the measured force (the observer's reference)"),
    ("mpc_kf", "`mpc-kf`: the same MPC on the Kalman filter's estimate"),
    ("scipy_mpc_finite_difference", "scipy baseline, finite-difference gradient"),
    ("scipy_mpc_exact", "scipy baseline, exact gradient"),
)


def _us(v: float) -> str:
    return f"{v / 1e3:.3g} ms" if v >= 1e3 else f"{v:.3g} us"


def _bench_mpc(data: dict[str, Any]) -> str:
    # One MPC step per solver and warm start, the observer's cost and the targets.
    res, ra, met, tg = data["results"], data["ratios"], data["met"], data["targets"]
    err = res.get("exact_error_n", {})
    far = {"daqp_mpc": err.get("daqp_max"), "osqp_mpc": err.get("osqp_max")}
    rows = [
        "| | median | p99 | iterations | distance to the exact optimum (N) |",
        "|---|---|---|---|---|",
    ]
    for key, label in _MPC_ROWS:
        r = res[key]
        it = r.get("iterations_median")
        d = far.get(key)
        rows.append(
            f"| {label} | {_us(r['median_us'])} | {_us(r['p99_us'])} | "
            f"{'' if it is None else format(it, 'g')} | {'' if d is None else format(d, '.2g')} |"
        )
    loop = res["closed_loop_10s_mpc_s"]["median_s"]
    rows.append(f"| 10 s closed loop, MPC on the paper plant | {loop:.3g} s | | | |")
    words = {True: "met", False: "not met"}
    kf = ", ".join(f"{x:.2f}" for x in res["kf_over_mpc_rounds"])
    rows += [
        "",
        f"Ratios in the same run: DAQP over OSQP {ra['daqp_over_osqp']:.2f} (p99 "
        f"{ra['daqp_p99_over_osqp_p99']:.2f}; target at most {tg['daqp_over_osqp_max']:g}: "
        f"**{words[met['daqp_over_osqp_max']]}**); scipy over OSQP {ra['scipy_fd_over_osqp']:.0f}x "
        f"(finite differences) and {ra['scipy_exact_over_osqp']:.0f}x (exact gradient; target "
        f"at least {tg['speedup_vs_scipy_min']:g}x: **{words[met['speedup_vs_scipy_min']]}** "
        f"and **{words[met['speedup_vs_scipy_exact_gradient_min']]}**); the observer's cost, "
        f"`mpc-kf` over `mpc` on the measured force, {ra['kf_over_mpc']:.2f} (rounds {kf}; "
        f"target at most {tg['kf_over_mpc_max']:g}: **{words[met['kf_over_mpc_max']]}**); the "
        f"DAQP plan's distance to the exact optimum within {tg['daqp_exact_error_max_n']:g} N: "
        f"**{words[met['daqp_exact_error_max_n']]}**; the 10 s closed loop within "
        f"{tg['closed_loop_10s_max_s']:g} s: **{words[met['closed_loop_10s_max_s']]}**.",
    ]
    return "\n".join(rows + ["", _stamp(data, "vaisdc-mj bench mpc")])


#: The benches whose records feed blocks (`collect` takes these in).
BENCH_BLOCKS = {"sim": "bench-sim", "eval": "bench-eval", "mpc": "bench-mpc"}

#: Block renderers by name: each takes its JSON document and returns the block's Markdown.
BLOCKS: dict[str, Callable[[dict[str, Any]], str]] = {
    "bench-sim": _bench_sim,
    "bench-eval": _bench_eval,
    "bench-mpc": _bench_mpc,
    "gap-rungs": _gap_rungs,
    "gap-others": _gap_others,
    "claims": _claims,
    "randomized": _randomized,
    "transfer": _transfer,
    "gap-segments": _gap_segments,
    "gap-oracle": _gap_oracle,
    "linearize": _linearize,
    "orders": _orders,
    "envelope": _envelope,
    "order-closure": _order_closure,
    "sensing": _sensing,
    "filter-consistency": _filter_consistency,
    "filters": _filters,
    "sensor-models": _sensor_models,
    "vae-claims": _vae_claims,
}
