"""reports/metaworld.md laid out like thesis Table 6.1: tasks as columns, Overall last; the published rows in a
separate, labelled block."""

from __future__ import annotations

from typing import Any

import pandas as pd

from pipeline.langtomo.figures import sweep_points
from pipeline.report import markdown_table
from pipeline.report.claims import claim_from_outcomes, claims_markdown
from pipeline.report.outcomes import CONTROL, NO_SEED, TREATMENT, concat_outcomes, outcome_rows

# the claims eval_metaworld tests (pipeline/report/claims.py): id, where, statement, treatment row, control row,
# interval_seeds ("joint": the same System 1 / models in both rows, fed another flow)
CLAIMS = [
    ("ltm_s_vs_bc_scratch", "Table 6.1", "LTM-S succeeds more often than BC-Scratch", "ltm_s", "bc_scratch",
     "independent"),
    ("ltm_s_vs_zero_flow", "ours (control)", "LTM-S succeeds more often fed System 2's forecast than zero flow",
     "ltm_s", "ltm_s_zero_flow", "joint"),
    ("ltm_h_vs_zero_flow", "ours (control)", "LTM-H succeeds more often fed System 2's forecast than zero flow",
     "ltm_h", "ltm_h_zero_flow", "joint"),
]
# the oracle gates (split val only): each learned System 1 fed perfect motion (the expert's own next frames), before
# its claims are trusted; id, treatment row, control row, interval_seeds, the rule it must pass (None: shown beside)
GATES = [
    ("ltm_s_oracle_vs_zero_flow", "ltm_s_oracle", "ltm_s_zero_flow", "joint",
     "LTM-S fed the oracle at least 2x and 10 points above its zero-flow rate, the interval above 0"),
    ("ltm_s_oracle_vs_bc_scratch", "ltm_s_oracle", "bc_scratch", "independent",
     "LTM-S fed the oracle at least BC-Scratch's rate"),
    ("ltm_h_oracle_vs_bc_scratch", "ltm_h_oracle", "bc_scratch", "independent",
     "LTM-H (controller) fed the oracle above BC-Scratch, the interval above 0 (thesis with forecasts: 52.1 vs 16.2)"),
    ("ltm_h_object_oracle_vs_bc_scratch", "ltm_h_object_oracle", "bc_scratch", "independent", None),
]
TRIVIAL_ROW, TRIVIAL_ARM = "random", "random_policy"  # MetaWorld's trivial predictor: the random policy
# every learned row's models come from stage langtomo, trained at params `seed` (0 in params.yaml and
# configs/quality.yaml), which reports/metaworld.json does not record; the random policy has no training seed
MODEL_SEED = 0
INTERVAL_OVER = "starts (task, seed)"

SHORT = {"door-open-v3": "door-open", "door-close-v3": "door-close", "basketball-v3": "basketball",
         "shelf-place-v3": "shelf-place", "button-press-v3": "btn-press", "button-press-topdown-v3": "btn-top",
         "faucet-close-v3": "faucet-close", "faucet-open-v3": "faucet-open", "handle-press-v3": "handle-press",
         "hammer-v3": "hammer", "assembly-v3": "assembly"}
# Table 6.1 of the thesis: success % over 3 cameras × 25 seeds, AVDC's protocol at paper scale
THESIS_TABLE_6_1 = {
    "BC-Scratch": [21.3, 36.0, 0.0, 0.0, 34.7, 12.0, 18.7, 17.3, 37.3, 0.0, 1.3, 16.2],
    "BC-R3M": [1.3, 58.7, 0.0, 0.0, 36.0, 4.0, 18.7, 22.7, 28.0, 0.0, 0.0, 15.4],
    "UniPi (With Replan)": [0.0, 36.0, 0.0, 0.0, 6.7, 0.0, 4.0, 9.3, 13.3, 4.0, 0.0, 6.1],
    "AVDC (Flow)": [0.0, 0.0, 0.0, 0.0, 1.3, 40.0, 42.7, 0.0, 66.7, 0.0, 0.0, 13.7],
    "AVDC (Default)": [72.0, 89.3, 37.3, 18.7, 60.0, 24.0, 53.3, 24.0, 81.3, 8.0, 6.7, 43.1],
    "LTM-H": [76.0, 94.7, 38.0, 15.2, 82.0, 84.7, 41.3, 33.3, 97.3, 4.2, 6.9, 52.1],
    "LTM-S": [77.3, 95.0, 39.0, 18.7, 82.0, 84.3, 46.7, 35.3, 98.0, 6.7, 6.9, 53.6],
}
NAMES = {"expert": "expert (scripted, bound)", "random": "random (bound)", "bc_scratch": "BC-Scratch",
         "ltm_s": "LTM-S", "ltm_h": "LTM-H"}


def _start_items(episodes: list[dict[str, Any]], row: str) -> dict[str, tuple[float, str, str]]:
    """{"<task>/<camera>/<seed>": (success, cluster "<task>/<seed>", stratum task)} of one row's episodes."""
    return {f"{e['task']}/{e['camera']}/{e['seed']}": (float(e["success"]), f"{e['task']}/{e['seed']}", e["task"])
            for e in episodes if e["policy"] == row}


def _common_starts(m: dict[str, Any], rows: list[str]) -> tuple[dict[str, dict[str, tuple[float, str, str]]],
                                                                 list[str], str]:
    """Each present row's episodes on the starts every present row ran, the sorted common items, and a note naming
    the rows that ran more (a row with fewer evaluation seeds shares the first starts of the others)."""
    by_row = {r: _start_items(m["episodes"], r) for r in rows if r in m["policies"]}
    common = sorted(set.intersection(*(set(v) for v in by_row.values()))) if by_row else []
    more = [f"{r} {len(v)}" for r, v in by_row.items() if len(v) > len(common)]
    note = f"scored on the {len(common)} episodes every arm ran (episodes run: {', '.join(more)})" if more else ""
    return by_row, common, note


def metaworld_outcomes(m: dict[str, Any]) -> pd.DataFrame:
    """The outcome table of every claim of CLAIMS (pipeline/report/outcomes.py) from reports/metaworld.json's
    episodes: item "<task>/<camera>/<seed>", cluster the start "<task>/<seed>" (its cameras nested in it), stratum
    the task (rliable's stratified bootstrap), value the episode's success; arms the treatment row, the control
    row and the random policy (`random_policy`, seed −1), each on the starts all three ran (paired by start)."""
    frames = []
    pairs = [(cid, t, c) for cid, _, _, t, c, _ in CLAIMS]
    if m["protocol"].get("split") == "val":
        pairs += [(gid, t, c) for gid, t, c, _, _ in GATES]
    for cid, treatment, control in pairs:
        by_row, common, _ = _common_starts(m, [treatment, control, TRIVIAL_ROW])
        for row, arm, seed in ((treatment, TREATMENT, MODEL_SEED), (control, CONTROL, MODEL_SEED),
                               (TRIVIAL_ROW, TRIVIAL_ARM, NO_SEED)):
            if row in by_row:
                scored = [by_row[row][item] for item in common]
                frames.append(outcome_rows(cid, arm, common, [v for v, _, _ in scored], seed=seed,
                                           clusters=[c for _, c, _ in scored], strata=[s for _, _, s in scored]))
    return concat_outcomes(frames)


def thesis_overall(row: str) -> float | None:
    """The row's overall success % in Table 6.1 of the thesis, None where the thesis has no such row."""
    published = THESIS_TABLE_6_1.get(NAMES.get(row, ""))
    return None if published is None else published[-1]


def metaworld_claims(m: dict[str, Any], outcomes: pd.DataFrame | None = None) -> list[dict[str, Any]]:
    """Each claim of CLAIMS from its rows of `outcomes` (default: metaworld_outcomes(m)): success differences paired
    by start, bootstrapped over starts within tasks, against the control row and the random policy on the same
    starts; a row that did not run is said so."""
    outcomes = metaworld_outcomes(m) if outcomes is None else outcomes
    out = []
    for cid, where, statement, treatment, control, interval_seeds in CLAIMS:
        note = _common_starts(m, [treatment, control, TRIVIAL_ROW])[2]
        missing = [r for r in (treatment, control, TRIVIAL_ROW) if r not in m["policies"]]
        published = (thesis_overall(treatment), thesis_overall(control))  # Table 6.1, e.g. 53.6 vs 16.2 %
        both = None not in published
        gap = round((published[0] - published[1]) / 100, 6) if both else None
        figure = f"{NAMES[treatment]} {published[0]} % vs {NAMES[control]} {published[1]} %" if both else ""
        notes = [f"row(s) not in eval_metaworld.policies: {', '.join(missing)}" if missing else "", note]
        out.append(claim_from_outcomes(
            outcomes, cid, where, statement, "success rate", thesis_figure=figure, thesis_gap=gap,
            split=split_text(m), interval_over=INTERVAL_OVER, interval_seeds=interval_seeds,
            note="; ".join(n for n in notes if n)))
    return out


def split_text(m: dict[str, Any]) -> str:
    """Which starts a claim or gate was scored on: the held-out evaluation seeds (test) or the stage's own val ones."""
    seeds = ", ".join(map(str, m["protocol"]["seeds"]))
    if m["protocol"].get("split") == "val":
        return f"val: closed-loop episodes from eval_metaworld.val_seeds ({seeds}), every arm on the same (task, " \
               "camera, seed) starts"
    return f"test: closed-loop episodes from the held-out evaluation seeds ({seeds}), every arm on the same " \
        "(task, camera, seed) starts"


def gate_passed(gid: str, claim: dict[str, Any]) -> bool | None:
    """A gate's verdict from its claim (diff = treatment − control, ci95 its interval over starts); None: not
    measured or no rule."""
    t, c, ci = claim["treatment"], claim["control"], claim["ci95"]
    if t is None or c is None or ci is None:
        return None
    if gid == "ltm_s_oracle_vs_zero_flow":
        return t >= 2 * c and t - c >= 0.10 and ci[0] > 0
    if gid == "ltm_s_oracle_vs_bc_scratch":
        return t >= c
    if gid == "ltm_h_oracle_vs_bc_scratch":
        return ci[0] > 0
    return None


def metaworld_gates(m: dict[str, Any], outcomes: pd.DataFrame) -> list[dict[str, Any]]:
    """The oracle gates of GATES on split val, each a claim of the claims layer (paired by start, bootstrapped over
    starts within tasks) with its rule and whether it passed; none on test."""
    if m["protocol"].get("split") != "val":
        return []
    out = []
    for gid, treatment, control, interval_seeds, rule in GATES:
        note = _common_starts(m, [treatment, control, TRIVIAL_ROW])[2]
        missing = [r for r in (treatment, control, TRIVIAL_ROW) if r not in m["policies"]]
        notes = [f"row(s) not in eval_metaworld.policies: {', '.join(missing)}" if missing else "", note]
        claim = claim_from_outcomes(outcomes, gid, "ours (oracle gate)", rule or "shown beside the gates",
                                    "success rate", split=split_text(m), interval_over=INTERVAL_OVER,
                                    interval_seeds=interval_seeds, note="; ".join(n for n in notes if n))
        out.append({**claim, "rule": rule, "passed": gate_passed(gid, claim) if rule else None})
    return out


def gates_section(gates: list[dict[str, Any]]) -> str:
    """reports/eval_metaworld.md's gates: each oracle row against its control, its rule and the verdict."""
    if not gates:
        return ""
    pct = lambda v: "—" if v is None else f"{100 * v:.1f}"  # noqa: E731
    rows = [[g["id"], pct(g["treatment"]), pct(g["control"]),
             "—" if g["ci95"] is None else f"[{100 * g['ci95'][0]:.1f}, {100 * g['ci95'][1]:.1f}]", g["n"],
             g["rule"] or "(beside)", {True: "passed", False: "not passed", None: "—"}[g["passed"]]] for g in gates]
    return ("\n## Oracle gates (val)\n\n" + markdown_table(
        ["gate", "oracle row %", "control %", "difference 95 % interval (points)", "episodes", "rule", "verdict"],
        rows) + "\n")


CLAIMS_HEADING = "## Claims\n"


def claims_section(claims: list[dict[str, Any]]) -> str:
    """reports/eval_metaworld.md's claims section: its heading and the claims table (pipeline/report/claims.py)."""
    return f"{CLAIMS_HEADING}\n{claims_markdown(claims)}"


def eval_metaworld_markdown(overall: dict[str, float], claims: list[dict[str, Any]],
                            gates: list[dict[str, Any]] | None = None) -> str:
    """reports/eval_metaworld.md: the overall rates, then the claims, then (split val) the oracle gates."""
    return ("# eval_metaworld\n\nOverall success: " + ", ".join(f"{p} {v:.3f}" for p, v in overall.items())
            + ". Per task and camera, with the published rows: metaworld.md.\n\n" + claims_section(claims)
            + gates_section(gates or []))


def scarce_label_rows(m: dict[str, Any]) -> list[list[Any]]:
    """[N, camera, LTM-S %, BC-Scratch %, LTM-S − BC-Scratch points] of the `_n<N>` rows (System 2's motion)."""
    points = sweep_points(m["policies"])
    ltm, bc = dict(points.get("ltm_s", [])), dict(points.get("bc_scratch", []))
    return [[n, c, 100 * ltm[n][c], 100 * bc[n][c], 100 * (ltm[n][c] - bc[n][c])]
            for n in sorted(set(ltm) & set(bc)) for c in m["protocol"]["cameras"]]


def forecast_rows(m: dict[str, Any]) -> list[list[Any]]:
    """For each row with `_zero_flow` / `_oracle` siblings: [row, overall %, zero-flow %, oracle %, the tasks it
    solves at least once where zero flow never does]."""
    pol, out = m["policies"], []
    for name, r in pol.items():
        zero, oracle = pol.get(f"{name}_zero_flow"), pol.get(f"{name}_oracle")
        if zero is None and oracle is None:
            continue
        wins = [SHORT.get(t, t) for t in m["protocol"]["tasks"] if zero and r["tasks"][t] > 0 and zero["tasks"][t] == 0]
        out.append([name, 100 * r["overall"], "" if zero is None else 100 * zero["overall"],
                    "" if oracle is None else 100 * oracle["overall"], ", ".join(wins) or "none"])
    return out


def _interval(ci: list[float] | None) -> str:
    return "" if ci is None else f"[{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]"


def metaworld_markdown(m: dict[str, Any]) -> str:
    p = m["protocol"]
    tasks = p["tasks"]
    headers = ["policy", *[SHORT.get(t, t) for t in tasks], "Overall", "95 % interval", "episodes"]
    rows = [[NAMES.get(name, name), *[100 * r["tasks"][t] for t in tasks], 100 * r["overall"],
             _interval(r.get("ci95")), r["episodes"]] for name, r in m["policies"].items()]
    thesis_headers = ["thesis (Table 6.1)", *SHORT.values(), "Overall"]
    thesis = [[name, *vals] for name, vals in THESIS_TABLE_6_1.items()]
    cams = [[NAMES.get(name, name), *[100 * r["cameras"][c] for c in p["cameras"]], r["mean_steps"]]
            for name, r in m["policies"].items()]
    return "\n".join([
        "# eval_metaworld: closed-loop MetaWorld success\n",
        f"Success rate (%) = `info[\"success\"]` within {p['max_steps']} steps, over cameras "
        f"{', '.join(p['cameras'])} × the first seeds of {', '.join(map(str, p['seeds']))} per task (each row's count: "
        "its episodes; seeds disjoint from every training seed); the interval is the 95 % Student-t interval of the "
        "success rate over the row's episodes. Every (task, camera, seed) began from one simulator state whichever "
        "policy ran it: "
        f"{'yes' if p['same_starts'] else 'NO'}. `_oracle`: System 1 fed the flow of the expert's own next frames "
        "from the same simulator state; `_zero_flow` / `_last_flow`: no motion / the last observed motion. Model "
        f"calls in {'bf16 autocast' if p.get('bf16') else 'fp32'} (eval_metaworld.bf16).\n",
        "## This run\n", markdown_table(headers, rows),
        "## Published (thesis Table 6.1: 11 tasks × 3 cameras × 25 seeds, paper scale; not this run)\n",
        markdown_table(thesis_headers, thesis),
        "## Per camera, and mean episode length\n",
        markdown_table(["policy", *p["cameras"], "mean steps"], cams),
        *(["## Scarce labels: LTM-S against BC-Scratch fitted on N demos a task\n",
           "Both fitted on the first N training demos of each task on the sweep's cameras (langtomo.sweep_cameras); "
           "System 2 learned from every action-free video. Other cameras test viewpoint transfer. Figure: "
           "`plots/metaworld/success_vs_demos.png`.\n",
           markdown_table(["N", "camera", "LTM-S", "BC-Scratch", "LTM-S − BC (points)"], scarce)]
          if (scarce := scarce_label_rows(m)) else []),
        *(["## Does System 2's forecast matter?\n",
           "The same System 1 fed System 2's forecast, no motion (`_zero_flow`) or the expert's own next frames "
           "(`_oracle`): the gap to the oracle is System 2's, the gap to zero flow what its forecast adds.\n",
           markdown_table(["row", "System 2 flow", "zero flow", "oracle flow", "tasks solved where zero flow never "
                           "is"], forecast)] if (forecast := forecast_rows(m)) else []),
        "Tables 6.5 (human demonstrations) and 6.6 (iThor) are out of scope: neither data set exists here.\n",
        "Rollout videos with the flow System 1 follows drawn as arrows: `plots/metaworld/`.\n",
    ])
