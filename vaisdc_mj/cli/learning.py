"""The VAE-MPC's data and model: make-dataset and train-vae."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any

from vaisdc_mj.cli.options import int_in, number_arg, path_arg, positive_int, seed_arg
from vaisdc_mj.cli.output import prepare_out, progress_bar, provenance, say
from vaisdc_mj.studies.vae.defaults import REPORT_DATASET as DS  # (plain values: light)
from vaisdc_mj.studies.vae.defaults import REPORT_VAE as VAE


def add_commands(sub: Any) -> dict[str, Callable[[argparse.Namespace], int]]:
    """Add this group's commands to ``sub``; return their handlers by command name."""
    _add_make_dataset(sub)
    _add_train_vae(sub)
    return {"make-dataset": _cmd_make_dataset, "train-vae": _cmd_train_vae}


def _add_make_dataset(sub: Any) -> None:
    """The ``make-dataset`` command's options."""
    ds = sub.add_parser(
        "make-dataset", help="MPC closed-loop data for the VAE (defaults: the main job's)"
    )
    ds.add_argument("--out", required=True, type=path_arg, help="dataset folder")
    ds.add_argument(
        "--episodes",
        type=int_in(2),
        default=DS["episodes"],
        help=f"episodes (default {DS['episodes']}, the main job's)",
    )
    ds.add_argument(
        "--seed", type=seed_arg, default=DS["seed"], help=f"seed (default {DS['seed']})"
    )
    ds.add_argument(
        "--duration",
        type=number_arg,
        default=DS["duration"],
        help=f"episode length, s (default {DS['duration']:g})",
    )
    ds.add_argument("--plant", default="paper", help="a registered plant (default paper)")
    ds.add_argument("--segments", type=positive_int, default=None, help="chain segments N")


def _add_train_vae(sub: Any) -> None:
    """The ``train-vae`` command's options."""
    tv = sub.add_parser(
        "train-vae", help="train the conditional VAE on a dataset (defaults: the main job's)"
    )
    tv.add_argument("--data", required=True, type=path_arg, help="a make-dataset folder")
    tv.add_argument("--out", required=True, type=path_arg, help="checkpoint file")
    tv.add_argument(
        "--epochs",
        type=positive_int,
        default=VAE["epochs"],
        help=f"at most this many epochs (default {VAE['epochs']})",
    )
    tv.add_argument(
        "--batch",
        type=positive_int,
        default=VAE["batch"],
        help=f"batch size (default {VAE['batch']}; the paper's 64)",
    )
    tv.add_argument(
        "--lr",
        type=number_arg,
        default=VAE["lr"],
        help=f"Adam learning rate (default {VAE['lr']:g}; the paper's 1e-3)",
    )
    tv.add_argument(
        "--patience",
        type=int_in(0),
        default=VAE["patience"],
        help=f"early stopping after this many epochs without a better validation "
        f"loss, the best epoch kept (default {VAE['patience']}; 0: none, the paper's)",
    )
    tv.add_argument("--seed", type=seed_arg, default=0, help="seed (default 0)")
    tv.add_argument(
        "--beta",
        type=number_arg,
        default=VAE["beta"],
        help=f"KL weight (default {VAE['beta']:g}; the paper's 1e-3)",
    )
    tv.add_argument("--model", default="cvae", help="cvae (the paper's) or mlp (its decoder alone)")


def _cmd_make_dataset(args: argparse.Namespace) -> int:
    from vaisdc_mj.studies.vae.dataset import DatasetConfig, make_dataset

    cfg = DatasetConfig(
        episodes=args.episodes,
        seed=args.seed,
        duration=args.duration,
        plant=args.plant,
        segments=args.segments,
    )
    out = prepare_out(args.out)
    bar = progress_bar(cfg.episodes, "episodes")
    path = make_dataset(cfg, out, progress=lambda k, n: bar(f"episode {k}/{n}"))
    print(f"wrote {path}")
    return 0


def _cmd_train_vae(args: argparse.Namespace) -> int:
    from vaisdc_mj.studies.vae.dataset import load_dataset
    from vaisdc_mj.studies.vae.model import VAEConfig, save_checkpoint, train_vae
    from vaisdc_mj.studies.vae.vae_figures import plot_loss

    data = load_dataset(args.data)
    cfg = VAEConfig(
        epochs=args.epochs,
        seed=args.seed,
        beta=args.beta,
        model=args.model,
        batch=args.batch,
        lr=args.lr,
        patience=args.patience or None,
    )
    prepare_out(args.out.parent)

    bar = progress_bar(cfg.epochs, "epochs") if sys.stderr.isatty() else None

    def prog(e: int, n: int, tr: float, va: float) -> None:
        if bar is not None:
            bar(f"loss {tr:.4f} / {va:.4f}")
        elif e == 1 or e % 10 == 0 or e == n:
            say(f"epoch {e}/{n}: training loss {tr:.4f}, validation loss {va:.4f}")

    ckpt = train_vae(data, cfg, progress=prog)
    save_checkpoint(ckpt, args.out)
    provenance(
        args.out.with_name(args.out.name + ".json"),
        args,
        {"vae": cfg, "dataset": str(args.data), "dataset_hash": data.content_hash},
        args.seed,
    )
    fig = plot_loss(ckpt["history"], args.out.with_suffix(".loss.png"))
    print(f"wrote {args.out} and {fig}")
    return 0
