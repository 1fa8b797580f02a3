"""The course map of the report (issue 25): where the reported policies drove, and how hard they
swung, on the figure the report's first screen shows.

Per trainer of the run's controls: the learned reward's policies beside one control's (``control``,
by default ``kai``, the hand reward the experts were trained on), every reported seed's line on the
course, coloured by |a_y| physical with the comfort threshold on the scale
(``rollout.figures.plot_course_map``). A controls cell's record keeps no trackPos, so the lines
come from driving the policies again. The reward check (``reward_check.controls_groups``) already
re-drives every controls cell exactly as it was judged (one car, the cell's seed, no steering
noise) and keeps those runs: the map draws them and drives nothing again. A run without controls
shows the shaped stage's policies, re-driven here the same way.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

__all__ = ["MAP_FIGURE", "DEFAULT_CONTROL", "controls_panels", "shaped_runs", "shaped_panels", "run_course_map"]

MAP_FIGURE = "figures/course_map.png"
DEFAULT_CONTROL = "kai"  # the experts' hand reward: the control a reader compares the learned reward with first


def _panel(trainer: str, reward: str, judged: Sequence[Mapping[str, Any]], drawn: Sequence[tuple[int, Any]],
           stage: str = "") -> tuple[str, dict[str, Any], dict[str, Any]]:
    """(title, {label: Trajectory}, results.json row) of one panel: ``judged`` the condition's
    per-seed records (the comfortable count is theirs, as the report's tables give it), ``drawn``
    the re-driven (seed, Trajectory) runs."""
    comfortable = sum(bool(r.get("comfortable")) for r in judged)
    title = f"{trainer} trainer{stage}, {reward} reward: {comfortable}/{len(judged)} comfortable"
    if len(drawn) < len(judged):
        title += f" ({len(drawn)} drawn)"
    seeds = sorted(int(s) for s, _ in drawn)
    runs = {f"seed {s}": t for s, t in sorted(drawn, key=lambda st: int(st[0]))}
    row = {"trainer": trainer, "reward": reward, "comfortable": comfortable, "n": len(judged), "seeds": seeds}
    return title, runs, row


def controls_panels(groups: Sequence[Any], conditions: Sequence[Mapping[str, Any]], control: str = DEFAULT_CONTROL
                    ) -> tuple[dict[str, dict[str, Any]], list[dict[str, Any]]]:
    """The panels of a run with controls: per trainer (in the controls' order) the learned reward,
    then ``control``, each from the reward check's re-driven controls group (``CheckGroup`` with
    ``trajectories``) and the condition's judged records (``conditions``: controls/summary.json's).
    A condition without a re-driven run is left out. Returns (panels for plot_course_map, rows)."""
    redriven = {(g.info.get("trainer"), g.info.get("reward")): g.trajectories for g in groups
                if g.source == "controls" and g.trajectories}
    judged = {(c["trainer"], c["reward"]): c["seeds"] for c in conditions}
    panels: dict[str, dict[str, Any]] = {}
    rows: list[dict[str, Any]] = []
    for trainer in dict.fromkeys(c["trainer"] for c in conditions):
        for reward in ("learned", control):
            if (trainer, reward) in judged and redriven.get((trainer, reward)):
                title, runs, row = _panel(trainer, reward, judged[(trainer, reward)], redriven[(trainer, reward)])
                panels[title] = runs
                rows.append(row)
    return panels, rows


def shaped_runs(run: str | Path, env_config: Any, seeds: Sequence[int]) -> list[tuple[int, Any]]:
    """The shaped stage's reported policies re-driven as the stage judged them (``shaped.judge``:
    one car, the seed, no steering noise); a seed without a saved policy is left out."""
    from ..agents.policy import Policy
    from ..rollout import rollout_course

    out = []
    for s in seeds:
        stem = Path(run) / "shaped" / f"policy_seed{int(s):03d}"
        if stem.with_suffix(".json").exists():
            traj = rollout_course(Policy.load(stem), env_config, num_cars=1, seed=int(s), steer_noise=0.0,
                                  meta={"id": stem.name, "seed": int(s)})[0]
            out.append((int(s), traj))
    return out


def shaped_panels(run: str | Path, env_config: Any, shaped_seeds: Sequence[Mapping[str, Any]]
                  ) -> tuple[dict[str, dict[str, Any]], list[dict[str, Any]]]:
    """The one panel of a run without controls: the shaped stage's policies (``shaped_seeds``: its
    per-seed records), re-driven here."""
    drawn = shaped_runs(run, env_config, [int(r["seed"]) for r in shaped_seeds])
    if not drawn:
        return {}, []
    trainer = next((r["trainer"] for r in shaped_seeds if r.get("trainer")), "shaped")
    title, runs, row = _panel(trainer, "learned", shaped_seeds, drawn, stage=" (shaped stage)")
    return {title: runs}, [row]


def run_course_map(run: str | Path, env_config: Any, groups: Sequence[Any], *, controls: Mapping[str, Any] | None,
                   shaped_seeds: Sequence[Mapping[str, Any]], threshold_g: float,
                   control: str = DEFAULT_CONTROL) -> dict[str, Any] | None:
    """Draw ``RUN/figures/course_map.png`` and return results.json's ``course_map`` entry (None,
    and nothing drawn, when there is nothing to draw: the run was judged outside the built-in
    simulator, whose course the map is, or no reported policy was saved).

    groups: the reward check's (``run_reward_check``); controls: controls/summary.json or None,
    then the shaped stage's policies (``shaped_seeds``, its per-seed records) are drawn."""
    from ..rollout.figures import plot_course_map
    from ..sim.track import load_track

    if getattr(env_config, "simulator", "builtin") != "builtin":
        return None
    if controls:
        panels, rows = controls_panels(groups, controls["conditions"], control)
        source = "controls"
        how = "re-driven as judged by the reward check (one car, the cell's seed, no steering noise), drawn from its runs"
        if not any(r["reward"] == control for r in rows):
            how += f"; no {control} policy of this run was re-driven, so the learned reward is shown alone"
    else:
        panels, rows = shaped_panels(run, env_config, shaped_seeds)
        source = "shaped"
        how = "re-driven as the shaped stage judged them (one car, the seed, no steering noise): this run has no controls"
    if not panels:
        return None
    track = load_track(env_config.track)
    per_trainer = [sum(r["trainer"] == t for r in rows) for t in dict.fromkeys(r["trainer"] for r in rows)]
    ncols = 2 if all(k == 2 for k in per_trainer) else 1  # learned | control side by side, one row a trainer
    seeds = max(len(r["seeds"]) for r in rows)
    plot_course_map(track, panels, Path(run) / MAP_FIGURE, threshold_g=threshold_g, ncols=ncols,
                    title=f"{track.name}: the line each reported policy drove ({seeds} seed{'s' if seeds != 1 else ''} a "
                          f"panel), coloured by |a_y| physical; red: the {threshold_g:g} g comfort threshold")
    return {"figure": MAP_FIGURE, "control": control, "source": source, "panels": rows,
            "note": f"Lines {how}; the lateral offset is the recorded trackPos × the road's half width; a red x marks "
                    f"where a run over {threshold_g:g} g peaks, a black square where a run that did not finish ended."}
