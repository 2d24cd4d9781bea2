"""``airground train CONFIG.yaml``: PPO taxi agent (TorchRL) into a policy artifact."""

from __future__ import annotations

from pathlib import Path

import typer

from cli.common import (
    ForceOpt,
    JsonOpt,
    SetOpt,
    State,
    config_from,
    console,
    examples,
    frame_table,
    print_json,
    progress,
    state_of,
    summary_table,
)
from pipeline.config import Config
from pipeline.errors import TrainingError, UsageError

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
    seeds: str | None = typer.Option(
        None, "--seeds", metavar="0-9|1,4,5",
        help="Train one policy per seed (train.seed), each its own artifact; on Ray with "
             "execution.engine=ray. Exit 1 when a seed failed."),
    force: bool = ForceOpt,
) -> None:
    """Train a PPO taxi agent with the curriculum from YAML; write a policy artifact."""
    from pipeline.rl.train import run_train
    if config_arg is not None and config is not None and config_arg != config:
        raise UsageError(f"two configs given ({config_arg} and --config {config}); pass one.")
    state = state_of(ctx)
    cfg = config_from(config_arg or config, sets)
    if seeds is not None:
        _train_seeds(state, cfg, seeds, graph, json_out, force, resume)
        return
    if cfg.train.task == "traffic":
        _train_traffic(state, cfg, graph, json_out, force, resume)
        return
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


def _train_traffic(state: State, cfg: Config, graph: str, json_out: bool, force: bool,
                   resume: bool) -> None:
    """``train.task: traffic``: continue a single-aircraft policy as a traffic-aware one."""
    from pipeline.traffic.traffic_train import run_train_traffic
    if resume:
        raise UsageError("--resume is for single-aircraft training; a traffic run restarts "
                         "(drop --resume).")
    with progress(state, enabled=not json_out) as callback:
        result = run_train_traffic(state.store, cfg, graph_ref=graph, force=force,
                                   progress=callback)
    summary = result.summary
    if json_out:
        print_json({"artifact": str(result.artifact.path), "reused": result.reused, **summary})
        return
    verb = "up to date (--force to retrain)" if result.reused else "wrote"
    shown = {k: v for k, v in summary.items() if k in _TRAFFIC_SHOWN and v is not None}
    console.print(summary_table(f"train (traffic) {result.artifact.label}: {verb} "
                                f"{result.artifact.path}", shown))


_TRAFFIC_SHOWN = ("airports", "started_from", "traffic_agents", "critic", "env_steps", "batches",
                  "wall_s", "eval_encounters_per_100", "eval_reached_share", "eval_delay_mean_s",
                  "eval_stops_per_aircraft", "eval_forbidden_waits", "eval_runway_incursions")


def _train_seeds(state: State, cfg: Config, seeds: str, graph: str, json_out: bool,
                 force: bool, resume: bool) -> None:
    """One policy per seed: a table (or JSON) of the artifacts; exit 1 when a seed failed."""
    from pipeline.train_seeds import parse_seeds, run_train_seeds
    if resume:
        raise UsageError("--resume continues one run; drop it with --seeds (finished seeds "
                         "are reused anyway).")
    with progress(state, enabled=not json_out) as callback:
        table = run_train_seeds(state.store, cfg, parse_seeds(seeds), graph_ref=graph,
                                force=force, progress=callback)
    if json_out:
        print_json({"seeds": table.to_dict("records")})
    else:
        console.print(frame_table(f"train: {len(table)} seeds", table))
    failed = table.loc[table["error"] != "", "seed"].tolist()
    if failed:
        raise TrainingError(f"seeds {failed} failed (see the error column); the other seeds' "
                            "artifacts were written. Fix the cause and run again.")


def register(app: typer.Typer) -> None:
    app.command("train", epilog=examples(
        "airground train configs/ppo.yaml",
        "airground train configs/ppo.yaml --set logger.backend=tensorboard",
        "airground train configs/paper.yaml --set 'env.airports=[CYUL]'",
    ))(train_command)
