"""``airground train-multi``: continue a single-aircraft policy with N aircraft sharing it."""

from __future__ import annotations

from pathlib import Path

import typer

from cli.common import (
    ForceOpt,
    JsonOpt,
    SetOpt,
    config_from,
    console,
    examples,
    graph_ids,
    print_json,
    progress,
    state_of,
    summary_table,
)


def train_multi_command(
    ctx: typer.Context,
    config: Path | None = typer.Argument(None, help="YAML config (e.g. configs/multi.yaml)."),
    policy: str | None = typer.Option(None, "--policy", "-p",
                                      help="Train artifact to start from (multi.policy)."),
    graph: str = typer.Option("latest", "--graph", "-g",
                              help="Graph (annotate-segments artifact): latest, id or path."),
    sets: list[str] | None = SetOpt,
    json_out: bool = JsonOpt,
    force: bool = ForceOpt,
) -> None:
    """Continue PPO in the multi-aircraft env (the study's strategy) into a train artifact."""
    from pipeline.traffic.multi_train import run_train_multi
    state = state_of(ctx)
    cfg = config_from(config, sets)
    with progress(state, enabled=not json_out) as callback:
        result = run_train_multi(state.store, cfg, policy_ref=policy, graph_ref=graph,
                                 force=force, progress=callback)
    artifact, reused = result.artifact, result.reused
    if json_out:
        print_json({"artifact": str(artifact.path), "reused": reused,
                    "summary": artifact.summary})
        return
    verb = "reused (up to date; --force to redo)" if reused else "wrote"
    rows = {k: v for k, v in artifact.summary.items() if not isinstance(v, list | dict)}
    console.print(summary_table(f"train-multi {artifact.label} on {graph_ids(artifact)}: "
                                f"{verb} {artifact.path}", rows))


def register(app: typer.Typer) -> None:
    app.command("train-multi", epilog=examples(
        "airground train-multi configs/multi.yaml --policy latest"))(train_multi_command)
