"""``horizon train``'s command line: the parser and ``main`` (SIGTERM and Ctrl-C stop resumably)."""

from __future__ import annotations

import argparse
import signal
from typing import Any

from horizon.losses import AdaptiveLoss
from horizon.training.model_setup import BATCHNORM_MODES
from horizon.training.trainer import Trainer


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="horizon train",
        description="Train a model preset on clips of one or more datasets (resumable).",
    )
    parser.add_argument("--preset", required=True, help="model preset (see 'horizon models')")
    parser.add_argument(
        "--data",
        nargs="+",
        required=True,
        metavar="SPEC",
        help="PATH[:weight], rotate:PATH[:weight] or imu:PATH[:weight] (replays --motion-from)",
    )
    parser.add_argument(
        "--motion-from",
        nargs="+",
        default=[],
        metavar="DRIVE",
        help="KITTI raw drive folders whose OXTS motion imu: sources replay",
    )
    parser.add_argument(
        "--mount-deg",
        nargs=3,
        type=float,
        default=None,
        metavar=("ROLL", "PITCH", "YAW"),
        help="imu: clips' fixed mount error range, +- degrees (default 8 8 2)",
    )
    parser.add_argument("--val", nargs="*", default=[], metavar="SPEC", help="validation datasets")
    parser.add_argument("--val-max-sequences", type=int, default=0, help="per spec; 0 = all")
    parser.add_argument("--epochs", type=int, required=True)
    parser.add_argument("--out", required=True, help="run folder (checkpoints and logs)")
    parser.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    parser.add_argument(
        "--init-from",
        metavar="CKPT",
        help="start from this checkpoint's weights with a fresh optimizer, learning-rate "
        "schedule and loss blend: a second training stage; a memoryless twin's checkpoint starts "
        "a temporal preset with the same trunk (its ConvLSTMs fresh, output projections at zero); "
        "--model-option may change only its input shape (input_width, input_height, fit)",
    )
    parser.add_argument("--batch-sequences", type=int, default=4, help="clips per batch (B)")
    parser.add_argument("--clip-length", type=int, default=8, help="frames per clip (S)")
    parser.add_argument("--clips-per-epoch", type=int, default=None, help="default: the dataset's")
    parser.add_argument(
        "--lr", type=float, default=0.0, help="peak learning rate (default: 0.1 x B*S/128)"
    )
    parser.add_argument(
        "--lr-scale",
        nargs="*",
        default=[],
        metavar="PREFIX=FACTOR",
        help="train the parameters whose names start with PREFIX at FACTOR x the scheduled rate "
        "(e.g. lstm.=40: fresh ConvLSTMs on a fine-tuned trunk); first match wins",
    )
    parser.add_argument("--warmup-steps", type=int, default=0, help="linear warm-up steps")
    parser.add_argument(
        "--optimizer",
        choices=("sgd", "adamw"),
        default="sgd",
        help="sgd: the paper's (momentum 0.9); adamw: for short fine-tuning runs",
    )
    parser.add_argument("--weight-decay", type=float, default=1e-4)
    parser.add_argument("--clip-grad", type=float, default=0.0, help="max grad norm (0 = off)")
    parser.add_argument("--loss", choices=AdaptiveLoss.MODES, default="adaptive")
    parser.add_argument(
        "--bn",
        choices=BATCHNORM_MODES,
        default="train",
        help="'freeze': backbone BatchNorm keeps its running statistics (for pretrained trunks); "
        "'freeze-all': every BatchNorm does (small batches of few clips)",
    )
    parser.add_argument(
        "--model-option", nargs="*", default=[], metavar="KEY=VALUE", help="preset overrides"
    )
    parser.add_argument(
        "--content-shape",
        nargs=2,
        metavar=("MODE", "TARGET"),
        default=None,
        help="content-shaped training (issue 31): each clip at its own aspect, scaled to a target "
        "width or area (MODE width|area, TARGET px or px^2; stride 32), batches of one shape; "
        "export the file with the same rule (horizon export --content-shaped --shape-mode MODE "
        "--shape-target TARGET)",
    )
    parser.add_argument(
        "--freeze-prefix",
        nargs="*",
        default=[],
        metavar="NAME",
        help="freeze parameters whose names start with these (e.g. backbone._conv_stem)",
    )
    parser.add_argument(
        "--channels-last",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="channels-last memory format (faster convolutions on CPU)",
    )
    parser.add_argument("--no-augment", action="store_true")
    parser.add_argument("--workers", type=int, default=1, help="data-loading worker processes")
    parser.add_argument(
        "--cache-mb", type=float, default=512.0, help="decoded-frame cache per process (MB)"
    )
    parser.add_argument(
        "--preload", action="store_true", help="decode frames into the cache before workers fork"
    )
    parser.add_argument("--prefetch", type=int, default=4, help="batches prefetched per worker")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: all cores)")
    parser.add_argument("--device", default=None, help="cpu or cuda (default: cuda if present)")
    parser.add_argument("--max-minutes", type=float, default=0.0, help="stop (resumably) after")
    parser.add_argument(
        "--fit-minutes",
        type=float,
        default=0.0,
        help="shorten the planned epochs at epoch ends so the whole schedule ends within this",
    )
    parser.add_argument("--max-steps", type=int, default=0, help="stop (resumably) at this step")
    parser.add_argument("--checkpoint-minutes", type=float, default=5.0, help="mid-epoch saves")
    parser.add_argument(
        "--keep-epochs",
        action="store_true",
        help="also keep every epoch's weights as OUT/epochs/epoch_NNN.pt (for weight averaging: "
        "python -m horizon.models.average)",
    )
    parser.add_argument(
        "--ema",
        type=float,
        default=0.0,
        metavar="DECAY",
        help="also keep an exponential moving average of the weights (e.g. 0.995), saved at epoch "
        "ends as OUT/ema.pt (and epochs/epoch_NNN_ema.pt with --keep-epochs); validation and "
        "best.pt stay on the trained weights; 0 = off",
    )
    parser.add_argument(
        "--state-reset",
        type=float,
        default=0.0,
        metavar="P",
        help="ConvLSTM networks: zero each clip's state before each frame with probability P "
        "(drawn from the seed and step, so a resume draws the same), training the network to "
        "estimate from any frame rather than lean on its state; 0 = off",
    )
    parser.add_argument(
        "--temporal-weight",
        type=float,
        default=0.0,
        metavar="W",
        help="add W x the mean movement of the error line between consecutive frames "
        "(horizon.losses.error_change: jitter and lag the true line did not make) to the loss; "
        "0 = off (the paper's loss)",
    )
    parser.add_argument(
        "--temporal-prefix",
        nargs="*",
        default=[],
        metavar="PREFIX",
        help="--temporal-weight's term trains only the parameters whose names start with a "
        "PREFIX (e.g. lstm.: the state learns to steady the line, the trunk and head train on the "
        "per-frame loss alone); default: every trainable parameter",
    )
    parser.add_argument(
        "--qat",
        action="store_true",
        help="quantisation-aware training: fold the trunk's BatchNorms into its convs and train it "
        "in fake int8 (int8 weights per channel, uint8 activations), so 'horizon export' writes a "
        "fully int8 trunk (horizon.models.quantized); EfficientNet presets only",
    )
    parser.add_argument(
        "--qat-calibration-steps",
        type=int,
        default=32,
        metavar="N",
        help="--qat: batches of training clips whose activation ranges calibrate the quantisers "
        "before the first step (forward only; the ranges are then frozen)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    trainer = Trainer(args)

    def request_stop(signum: int, _frame: Any) -> None:
        trainer.stop_requested = True
        trainer.log(f"signal {signum}: stopping after this step")

    previous = signal.signal(signal.SIGTERM, request_stop)
    try:
        finished = trainer.run()
    except KeyboardInterrupt:
        trainer.save_last()
        trainer.log("interrupted; last.pt saved, resume with --resume")
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    if finished:
        trainer.log(
            f"done: {trainer.epoch} epochs, {trainer.global_step} steps, {trainer.elapsed():.0f} s"
        )
    return 0
