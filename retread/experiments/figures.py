"""The paper's figures from measured data: each function writes a PNG and the numbers as CSV beside it.

- :func:`success_bars`          Fig. 9: success per sequence and evaluated method (mean ± std over sets)
- :func:`training_samples_bars` Fig. 10: samples to convergence per adapted pair and method
- :func:`sets_scatter`          Figs. 6-8: upstream result set vs downstream origin set, with goal samples
- :func:`calibration`           predicted vs measured pair/sequence success

Matplotlib runs headless (Agg); nothing here opens a window.
"""

from __future__ import annotations

import contextlib
import csv
import json
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from retread.errors import RetreadError
from retread.skills.zoo import adapted_manifests

CSV_SUFFIX = ".csv"
MAX_ARROWS = 120  # orientation arrows per set: more only hides the points


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


@contextlib.contextmanager
def _writing(path: Path):
    """An output path that cannot be written (a folder, a read-only place) is one line naming it, not a traceback."""
    try:
        yield
    except OSError as exc:
        raise RetreadError(f"cannot write {path} ({exc.strerror or exc}); pass another --out") from None


def _paths(path: Path) -> tuple[Path, Path]:
    path = Path(path)
    if path.suffix.lower() != ".png":
        path = path.with_suffix(".png")
    with _writing(path):
        path.parent.mkdir(parents=True, exist_ok=True)
    return path, path.with_suffix(CSV_SUFFIX)


def _write_csv(path: Path, rows: list[dict], fields: Sequence[str]) -> None:
    with _writing(path), Path(path).open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(fields), extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def _save(fig, png: Path) -> Path:
    fig.tight_layout()
    try:
        with _writing(png):
            fig.savefig(png, dpi=130)
    finally:
        _plt().close(fig)
    return png


# --- Fig. 9 ------------------------------------------------------------------------


def success_bars(report, path: Path) -> Path:
    """Grouped bars, one group per sequence (by length, then start), one bar per method; error bars = std over sets."""
    plt = _plt()
    png, table = _paths(path)
    rows = report.rows()
    _write_csv(table, rows, ["sequence", "length", "variant", "mean", "std", "n_sets", "n_episodes", "successes",
                             "wilson_low", "wilson_high"])
    sequences = list(dict.fromkeys(r["sequence"] for r in rows))
    methods = list(report.variants)
    by = {(r["sequence"], r["variant"]): r for r in rows}
    width = 0.8 / max(1, len(methods))
    x = np.arange(len(sequences))
    fig, ax = plt.subplots(figsize=(max(7.0, 0.9 * len(sequences) + 2), 4.5))
    for j, method in enumerate(methods):
        means = np.nan_to_num([by[(s, method)]["mean"] for s in sequences])
        stds = np.array([by[(s, method)]["std"] for s in sequences])
        yerr = [np.minimum(stds, means), np.minimum(stds, 1 - means)]  # ± std, kept inside [0, 1]
        ax.bar(x + (j - (len(methods) - 1) / 2) * width, means, width, yerr=yerr, capsize=2, label=method)
    ax.set_xticks(x)
    ax.set_xticklabels(sequences, rotation=40, ha="right", fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate (mean ± std over sets)")
    sets = report.n_sets()
    ax.set_title(f"{report.task} ({report.domain}): connected options, {sets} sets × {report.episodes_per_set} episodes")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, png)


# --- Fig. 10 -------------------------------------------------------------------------


def _manifests(files: list[Path]) -> list[dict]:
    out = []
    for file in files:
        try:
            out.append(json.loads(file.read_text()))
        except json.JSONDecodeError:
            continue
    return out


def training_samples_bars(library, path: Path) -> Path:
    """Samples to convergence per adapted pair and method (``steps`` if not converged, hatched), independent options as reference."""
    from retread.adaptation.adapters import pair_label  # the adaptation layer (scipy, sklearn): only for this figure

    plt = _plt()
    png, table = _paths(path)
    root = Path(library.root)
    rows = []
    for m in _manifests(sorted(root.glob("*/manifest.json"))):
        if m.get("kind", "independent") == "independent":
            samples = m.get("samples_to_convergence") or m.get("steps")
            rows.append({"kind": "independent", "pair": m.get("option", m.get("name")), "method": "independent",
                         "retrained": m.get("option"), "samples": samples, "converged": bool(m.get("converged"))})
    for m in _manifests(adapted_manifests(root)):
        converged = bool(m.get("converged"))
        samples = m.get("samples_to_convergence") if converged and m.get("samples_to_convergence") else m.get("steps")
        rows.append({"kind": "adapted", "pair": pair_label(library, m), "method": m.get("method", "?"),
                     "retrained": m.get("option"), "samples": samples, "converged": converged, "variant": m.get("name")})
    _write_csv(table, rows, ["kind", "pair", "method", "retrained", "samples", "converged", "variant"])

    independent = [r for r in rows if r["kind"] == "independent"]
    adapted = [r for r in rows if r["kind"] == "adapted"]
    # the slanted pair labels under the bars take about 0.05 in. of height per character
    longest = max((len(r["pair"]) for r in adapted), default=0)
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 3.5 + 0.05 * longest), gridspec_kw={"width_ratios": [1, 3]})
    if independent:
        bars = left.bar([r["pair"] for r in independent], [r["samples"] or 0 for r in independent], color="tab:blue",
                        edgecolor="black")
        for bar, r in zip(bars, independent):
            if not r["converged"]:
                bar.set_hatch("//")
    left.set_title("independent options (reference)")
    left.set_ylabel("env steps to convergence")
    left.tick_params(axis="x", rotation=40)
    if adapted:
        pairs = list(dict.fromkeys(r["pair"] for r in adapted))
        methods = list(dict.fromkeys(r["method"] for r in adapted))
        width = 0.8 / len(methods)
        x = np.arange(len(pairs))
        colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
        for j, method in enumerate(methods):
            for r in (r for r in adapted if r["method"] == method):
                i = pairs.index(r["pair"])
                right.bar(x[i] + (j - (len(methods) - 1) / 2) * width, r["samples"] or 0, width,
                          color=colors[j % len(colors)], edgecolor="black", hatch=None if r["converged"] else "//",
                          label=method if r is next(a for a in adapted if a["method"] == method) else None)
        right.set_xticks(x)
        right.set_xticklabels(pairs, rotation=30, ha="right", fontsize=8)
        from matplotlib.patches import Patch

        handles, labels = right.get_legend_handles_labels()
        handles.append(Patch(facecolor="white", edgecolor="black", hatch="//"))
        labels.append("not converged (budget used)")
        right.legend(handles, labels, fontsize=8)
    else:
        right.text(0.5, 0.5, f"no adapted options in {root / 'adapted'}", ha="center", va="center", transform=right.transAxes)
    right.set_title("adapted pairs: samples to convergence per method")
    right.grid(axis="y", alpha=0.3)
    left.grid(axis="y", alpha=0.3)
    return _save(fig, png)


# --- Figs. 6-8 --------------------------------------------------------------------------


def quat_x_axis(quat: np.ndarray) -> np.ndarray:
    """The x-axis of each wxyz quaternion's rotation (rows of unit vectors)."""
    q = np.atleast_2d(np.asarray(quat, dtype=np.float64))
    w, x, y, z = q.T
    return np.column_stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])


def scatter_sets(groups: Mapping[str, tuple[np.ndarray, np.ndarray]], path: Path, *,
                 goals: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None, title: str = "",
                 frame: str = "", seed: int = 0) -> Path:
    """3-D scatter of pose sets (label -> (pos (N, 3), quat (N, 4) wxyz)) with orientation arrows and marked goal poses."""
    plt = _plt()
    png, table = _paths(path)
    rng = np.random.default_rng(seed)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    rows = []
    colors = {"adapted": "tab:blue", "result": "tab:red", "origin": "tab:green"}  # "adapted" first: it qualifies the others
    palette = iter(["tab:red", "tab:green", "tab:blue", "tab:orange", "tab:purple", "tab:brown"])
    everything = np.concatenate([np.atleast_2d(pos).reshape(-1, 3) for pos, _ in groups.values()] or [np.zeros((1, 3))])
    spans = np.ptp(everything, axis=0)
    # one length for every set; the axes scale independently, so size it to the narrowest axis that is not flat
    length = 0.15 * max(float(spans[spans >= 0.05 * spans.max()].min()) if spans.max() > 0 else 0.0, 1e-3)
    for label, (pos, quat) in groups.items():
        pos, quat = np.atleast_2d(pos), np.atleast_2d(quat)
        color = next((c for key, c in colors.items() if key in label), None) or next(palette)
        ax.scatter(pos[:, 0], pos[:, 1], pos[:, 2], s=4, alpha=0.35, color=color, label=f"{label} ({len(pos)})")
        show = rng.choice(len(pos), size=min(MAX_ARROWS, len(pos)), replace=False) if len(pos) else []
        if len(show):
            axis = quat_x_axis(quat[show])
            ax.quiver(*pos[show].T, *axis.T, length=length, color=color, alpha=0.6, linewidth=0.6)
        for p, q in zip(pos, quat):
            rows.append({"set": label, "x": p[0], "y": p[1], "z": p[2], "qw": q[0], "qx": q[1], "qy": q[2], "qz": q[3]})
    markers = iter(["*", "o", "D", "^"])
    for label, (p, q) in (goals or {}).items():
        p, q = np.ravel(p), np.ravel(q)
        marker = next(markers, "X")
        ax.scatter([p[0]], [p[1]], [p[2]], s=180, marker=marker, facecolor="none" if marker == "o" else "gold",
                   edgecolor="black", linewidth=1.5, label=f"{label} goal", depthshade=False)
        rows.append({"set": f"goal:{label}", "x": p[0], "y": p[1], "z": p[2], "qw": q[0], "qx": q[1], "qy": q[2], "qz": q[3]})
    _write_csv(table, rows, ["set", "x", "y", "z", "qw", "qx", "qy", "qz"])
    suffix = f" [{frame}]" if frame else ""
    ax.set_xlabel("x" + suffix)
    ax.set_ylabel("y" + suffix)
    ax.set_zlabel("z" + suffix)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    return _save(fig, png)


def sets_scatter(library, upstream: str, downstream: str, path: Path, variant: str | None = None) -> Path:
    """Figs. 6-8: the upstream result set (successful ends) and the downstream origin set, in the downstream's start-pose frame.

    With ``variant`` (an adapted zoo entry of either option) its set is drawn too:
    an adapted upstream's result set (result methods) or an adapted downstream's
    origin set (origin methods). The RM-Centroid and RM-Density goal samples of
    the independent downstream origin set are marked.
    """
    from retread.adaptation.goals import centroid_goal, density_goal

    from retread.errors import choose

    domain = library.domain
    for option in (upstream, downstream):
        choose("option", option, domain.option_names)
    up = library.record(upstream)
    down = library.record(downstream)
    ends = up.successful_ends()
    if len(ends) == 0:
        raise RetreadError(f"{upstream} never succeeded in its recorded result set: nothing to plot")

    def pose(sampleset):
        pos, quat = domain.start_pose(downstream, sampleset.view())
        return np.asarray(pos), np.asarray(quat)

    groups = {f"{upstream} result": pose(ends), f"{downstream} origin": pose(down.origin)}
    if variant is not None:
        if not library.has(upstream, variant):
            raise RetreadError(f"no adapted entry {variant!r} in {library.root / 'adapted'}; list them with `retread zoo list`")
        retrained = library.entry(upstream, variant).option
        if retrained == upstream:
            adapted = library.record(upstream, variant).successful_ends()
            groups[f"{upstream} result, adapted"] = pose(adapted) if len(adapted) else (np.zeros((0, 3)), np.zeros((0, 4)))
        elif retrained == downstream:
            groups[f"{downstream} origin, adapted"] = pose(library.record(downstream, variant).origin)
        else:
            raise RetreadError(f"{variant!r} is an adaptation of {retrained!r}, not of {upstream!r} or {downstream!r}")
    pos, quat = groups[f"{downstream} origin"]
    goals = {}
    for name, goal in (("RM-Centroid", centroid_goal), ("RM-Density", density_goal)):
        i = goal(pos, quat)
        goals[name] = (pos[i], quat[i])
    title = (f"{upstream} result set vs {downstream} origin set ({domain.name}), "
             f"in {downstream}'s start-pose frame; arrows: rotated x-axis")
    return scatter_sets(groups, path, goals=goals, title=title, frame=f"{downstream} start pose")


# --- calibration ---------------------------------------------------------------------------


def calibration(pairs: Sequence[tuple[str, float, Mapping]], path: Path) -> Path:
    """Predicted (x) vs measured (y, Wilson 95 % error bars) success, one point per (label, predicted, measured)."""
    plt = _plt()
    png, table = _paths(path)
    rows = [{"label": label, "predicted": float(pred), "measured": float(m["rate"]), "low": float(m["low"]),
             "high": float(m["high"]), "n": m.get("n", "")} for label, pred, m in pairs]
    _write_csv(table, rows, ["label", "predicted", "measured", "low", "high", "n"])
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    ax.plot([0, 1], [0, 1], color="gray", linestyle="--", linewidth=1, label="perfect calibration")
    if rows:
        x = np.array([r["predicted"] for r in rows])
        y = np.array([r["measured"] for r in rows])
        err = np.array([[r["measured"] - r["low"] for r in rows], [r["high"] - r["measured"] for r in rows]])
        ax.errorbar(x, y, yerr=np.clip(err, 0, None), fmt="o", capsize=3, label="measured (95% Wilson)")
        for r in rows:
            ax.annotate(r["label"], (r["predicted"], r["measured"]), fontsize=7, xytext=(4, 4), textcoords="offset points")
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("predicted success (oracle)")
    ax.set_ylabel("measured success")
    ax.set_title("predicted vs measured success")
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(alpha=0.3)
    return _save(fig, png)


def calibration_points(prediction, report, method: str = "independent") -> list[tuple[str, float, dict]]:
    """(label, predicted, measured) for every plan pair and every prefix of the plan from its first option."""
    table = report.table()
    points = []
    for pair in prediction.pairs:
        label = f"{pair.upstream}-{pair.downstream}"
        row = table.get(label, {}).get(method)
        if row and row["n_episodes"]:
            points.append((label, pair.predicted_success, _measured(row)))
    plan = [step.option for step in prediction.plan]
    for k in range(3, len(plan) + 1):
        label = "-".join(plan[:k])
        row = table.get(label, {}).get(method)
        if row and row["n_episodes"]:
            points.append((label, prediction.sequence.prefix_success[k - 1], _measured(row)))
    return points


def _measured(row: dict) -> dict:
    return {"rate": row["successes"] / row["n_episodes"], "low": row["wilson_low"], "high": row["wilson_high"], "n": row["n_episodes"]}
