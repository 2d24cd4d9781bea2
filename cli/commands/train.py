"""``airground train CONFIG.yaml``: PPO taxi agent (TorchRL) into a policy artifact."""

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
    print_json,
    progress,
    state_of,
    summary_table,
)
from pipeline.errors import UsageError

_SHOWN = ("airports", "model_kind", "masked", "env_steps", "batches", "wall_s", "tables_s",
          "eval_delta_mean", "eval_success_rate", "frames_to_eval_target", "final_alpha",
          "training_pairs", "seed")


def train_command(
    ctx: typer.Context,
    config_arg: Path | None = typer.Argument(None, metavar="[CONFIG.yaml]",
                                             help="YAML config (e.g. configs/ppo.yaml)."),
    config: Path | None = typer.Option(None, "--config", "-c",
                                       help="YAML config file (same as the argument)."),
    graph: str = typer.Option("latest", "--graph", "-g", metavar="latest|ID|PATH",
                              help="Graph artifact to train on (default: latest of each "
                                   "airport in env.airports)."),
    sets: list[str] | None = SetOpt,
    json_out: bool = JsonOpt,
    resume: bool = typer.Option(False, "--resume",
                                help="Continue from the checkpoint of the same config."),
    force: bool = ForceOpt,
) -> None:
    """Train a PPO taxi agent with the curriculum from YAML; write a policy artifact."""
    from pipeline.rl.train import run_train
    if config_arg is not None and config is not None and config_arg != config:
        raise UsageError(f"two configs given ({config_arg} and --config {config}); pass one.")
    state = state_of(ctx)
    cfg = config_from(config_arg or config, sets)
    with progress(state, enabled=not json_out) as callback:
        result = run_train(state.store, cfg, graph_ref=None if graph == "latest" else graph,
                           force=force, resume=resume, progress=callback)
    summary = result.summary
    if json_out:
        print_json({"artifact": str(result.artifact.path), "reused": result.reused, **summary})
        return
    verb = "up to date (--force to retrain)" if result.reused else "wrote"
    rows = {k: summary[k] for k in _SHOWN if summary.get(k) is not None}
    console.print(summary_table(f"train {result.artifact.label}: {verb} {result.artifact.path}",
                                rows))


def register(app: typer.Typer) -> None:
    app.command("train", epilog=examples(
        "airground train configs/ppo.yaml",
        "airground train configs/ppo.yaml --set logger.backend=tensorboard",
        "airground train configs/paper.yaml --set 'env.airports=[CYUL]'",
    ))(train_command)
