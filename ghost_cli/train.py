"""`ghost train` and `ghost predict`: the path-proposal model on a store, and its masks on new footage."""

from __future__ import annotations

import argparse
import logging

logger = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    from ghost_cli.arguments import store_uri_argument
    from ghost_tasks.train.config import TrainConfig
    from ghost_tasks.train.model import ARCHITECTURES

    defaults = TrainConfig(store="", run_dir="")
    p = subparsers.add_parser(
        "train",
        help="train the path-proposal model on a store's labels",
        description="Train a path-proposal network (--arch) on the asymmetric loss. Pre-train: defaults. "
        "Finetune: --init CKPT --lr 1e-5 --epochs 10. From scratch: no --init.",
    )
    p.add_argument(
        "--store", required=True, type=store_uri_argument, help="store URI (path, s3://..., memory://...)"
    )
    p.add_argument(
        "--label-version", default=None, help="label version to train on (default: latest complete)"
    )
    p.add_argument("--run-dir", required=True, help="folder for metrics.jsonl, last.pt, best.pt")
    p.add_argument("--epochs", type=int, default=defaults.epochs, help=f"(default {defaults.epochs}, paper)")
    p.add_argument(
        "--lr", type=float, default=defaults.lr, help=f"Adam learning rate (default {defaults.lr:g}, paper)"
    )
    p.add_argument(
        "--size",
        default="x".join(map(str, defaults.size)),
        help="WIDTHxHEIGHT, multiples of 32 (default %(default)s, paper)",
    )
    p.add_argument(
        "--arch",
        default=defaults.model.arch,
        choices=tuple(ARCHITECTURES),
        help="; ".join(f"{name}: {arch.about}" for name, arch in ARCHITECTURES.items())
        + " (default %(default)s)",
    )
    p.add_argument("--device", default=defaults.device, help="auto, cpu or cuda (default %(default)s)")
    p.add_argument(
        "--init", default=None, metavar="CHECKPOINT", help="start from this checkpoint's weights (finetuning)"
    )
    p.add_argument(
        "--no-pretrained", action="store_true", help="random encoder init instead of ImageNet weights"
    )
    p.add_argument(
        "--encoder-weights",
        default=None,
        metavar="FILE",
        help="ImageNet encoder weights file (default: the arch's weights package, else HF / torch hub cache)",
    )
    p.add_argument("--resume", action="store_true", help="continue RUN_DIR/last.pt")
    p.add_argument("--batch-size", type=int, default=defaults.batch_size, help="(default %(default)s)")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="DataLoader workers (default: min(16, cpus-1) on CUDA, 0 on CPU)",
    )
    p.add_argument(
        "--max-steps", type=int, default=None, help="cap train and val batches per epoch (smoke runs)"
    )
    p.add_argument(
        "--skip-damaged", action="store_true", help="train around samples in damaged shards (each logged)"
    )
    p.add_argument(
        "--statuses",
        default=",".join(defaults.statuses),
        help="label statuses to train on, e.g. ok,stationary (non-ok frames train as empty masks; "
        "default %(default)s)",
    )
    p.add_argument(
        "--photometric",
        type=float,
        default=defaults.photometric,
        help="brightness/contrast/saturation jitter strength, 0 = off (default %(default)s)",
    )
    p.set_defaults(func=run_train)

    p = subparsers.add_parser(
        "predict",
        help="write path probability masks for an image, a folder or a video",
        description="Writes p x 255 as 8-bit PNG per frame into OUT; --overlay adds the frame with the mask "
        "in red (a video for a video).",
    )
    p.add_argument("input", help="image, folder of images, or video file")
    p.add_argument("--checkpoint", required=True, help="a ghost train checkpoint (best.pt / last.pt)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--overlay", action="store_true", help="also write the frames with the mask in red")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda (default %(default)s)")
    p.set_defaults(func=run_predict)


def run_train(args: argparse.Namespace) -> int:
    from ghost_tasks.config import parse_size
    from ghost_tasks.train import ModelConfig, TrainConfig, train
    from ghost_tasks.train.data import SIZE_MULTIPLE

    config = TrainConfig(
        store=args.store,
        run_dir=args.run_dir,
        label_version=args.label_version,
        model=ModelConfig(
            arch=args.arch, pretrained=not args.no_pretrained, encoder_weights=args.encoder_weights
        ),
        epochs=args.epochs,
        lr=args.lr,
        size=parse_size(args.size, native=False, multiple_of=SIZE_MULTIPLE),
        batch_size=args.batch_size,
        workers=args.workers,
        device=args.device,
        init=args.init,
        resume=args.resume,
        max_steps=args.max_steps,
        skip_damaged=args.skip_damaged,
        statuses=tuple(status.strip() for status in args.statuses.split(",") if status.strip()),
        photometric=args.photometric,
    )
    result = train(config, progress=True)
    metrics = result.metrics
    print(
        f"{result.epochs_done} epoch(s) in {result.run_dir}: best {result.best_checkpoint}"
        + (f", val_soft_iou {metrics['val_soft_iou']:.4f}" if "val_soft_iou" in metrics else "")
    )
    return 0


def run_predict(args: argparse.Namespace) -> int:
    from ghost_tasks.train import predict_path

    written = predict_path(args.input, args.checkpoint, args.out, overlay=args.overlay, device=args.device)
    print(f"wrote {len(written)} file(s) to {args.out}")
    return 0
