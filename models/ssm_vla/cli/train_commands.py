"""`ssm-vla train <model>`: one command group, one subcommand per model family (lam, vla)."""

from __future__ import annotations

import argparse

from ssm_vla.cli import lam_commands, vla_commands


def register(subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    train = subparsers.add_parser("train", parents=[common], help="train Farsighted-LAM or SSM-VLA on a dataset",
                                  description="Training. `train lam`: the Farsighted Latent Action Model; `train vla`: "
                                              "the SSM-VLA policy (or its ACT baseline) on the LAM's tokens.")
    models = train.add_subparsers(dest="train_model", metavar="MODEL", required=True)
    lam_commands.add_train_parser(models, common)
    vla_commands.add_train_parser(models, common)
