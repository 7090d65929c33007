"""reports/metaworld.md laid out like thesis Table 6.1: tasks as columns, Overall last; the published rows in a
separate, labelled block."""

from __future__ import annotations

from typing import Any

from pipeline.langtomo.figures import sweep_points
from pipeline.report import markdown_table
from pipeline.report.claims import make_claim

# the claims eval_metaworld tests (pipeline/report/claims.py): id, where, statement, treatment row, control row
CLAIMS = [
    ("ltm_s_vs_bc_scratch", "Table 6.1", "LTM-S succeeds more often than BC-Scratch", "ltm_s", "bc_scratch"),
    ("ltm_s_vs_zero_flow", "ours (control)", "LTM-S succeeds more often fed System 2's forecast than zero flow",
     "ltm_s", "ltm_s_zero_flow"),
    ("ltm_h_vs_zero_flow", "ours (control)", "LTM-H succeeds more often fed System 2's forecast than zero flow",
     "ltm_h", "ltm_h_zero_flow"),
]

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


def metaworld_claims(m: dict[str, Any]) -> list[dict[str, Any]]:
    """Each claim of CLAIMS on the same (task, camera, seed) starts: success differences paired by start, the
    random policy on those starts as the trivial predictor; a row that did not run is said so."""
    success = {(e["policy"], e["task"], e["camera"], e["seed"]): float(e["success"]) for e in m["episodes"]}
    random = m["policies"].get("random", {}).get("overall")
    out = []
    for cid, where, statement, treatment, control in CLAIMS:
        missing = [r for r in (treatment, control) if r not in m["policies"]]
        starts = [k[1:] for k in success if k[0] == treatment and (control, *k[1:]) in success]
        diffs = [success[(treatment, *s)] - success[(control, *s)] for s in starts]
        rates = [m["policies"][r]["overall"] if r in m["policies"] else None for r in (treatment, control)]
        figure = f"LTM-S {THESIS_TABLE_6_1['LTM-S'][-1]} % vs BC-Scratch {THESIS_TABLE_6_1['BC-Scratch'][-1]} %" \
            if cid == "ltm_s_vs_bc_scratch" else ""
        out.append(make_claim(cid, where, statement, "success rate", *rates, n=len(diffs), thesis_figure=figure,
                              trivial=("random policy" + ("" if random is not None else " (not run)"), random),
                              diffs=diffs or None, over="episodes (paired by start)",
                              seeds=min((m["policies"][r].get("seeds", len(m["protocol"]["seeds"]))
                                         for r in (treatment, control) if r in m["policies"]), default=0),
                              note=f"not run: {', '.join(missing)}" if missing else ""))
    return out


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
