"""Train TransFusion (CLI: scripts/train.py --help).

--dataset synth (default): one step = a batch of view pairs drawn by the synth PairSampler (2-8
camera rigs, occluders, appearance/colour jitter, crops rendered with scale/translation
jitter). --dataset h36m: Human3.6M prepared by H36M-Toolbox under --root, the paper's protocol
(config/protocols/h36m_paper.yaml). --dataset offline: a rig file + frames + gt.json folder
(a user's recordings, see datasets.py). All become official targets (targets.py) through one
code path (train_data.make_example) and are optimised with JointsMSE + the epipolar-field GPE
loss (losses.py), Adam with x0.1 step decays at fractions of the step budget (or at epochs).

Run outputs in --out (runs/<variant>/): checkpoints/step_*.pt (atomic, every --ckpt-every steps
and on SIGTERM/SIGINT; --resume continues from the latest), best.pt (best validation PCK),
train.csv, val.csv, training.png, model_latest.pt / model_best.pt (TorchScript exports), and
exports/step_N.pt (model_latest.pt of every --export-every step, kept for checkpoint selection).
Launch with MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=4294967295 in the environment (fresh pages
are slow on the build VM, glibc would otherwise return and re-fault the big activations each step).
"""
import argparse
import math
import os
import sys

import torch

from transfusion_pose import checkpoints, datasets, engine, train_data
from transfusion_pose.cpu import blas_core, resolve_precision
from transfusion_pose.model import TransFusion, TransFusionConfig, set_attention_dropout
from transfusion_pose.skeleton import UNION_JOINTS

# Training variants compared in the model card: (fusion, gpe, ray frame of the GPE input).
VARIANTS = {
    "fusion_gpe_pair": dict(fusion=True, gpe="geometry", gpe_frame="pair"),    # shipped
    "fusion_gpe_world": dict(fusion=True, gpe="geometry", gpe_frame="world"),  # official
    "fusion_no_gpe": dict(fusion=True, gpe="none", gpe_frame="none"),
    "single_view": dict(fusion=False, gpe="none", gpe_frame="none"),
}


def build_parser():
    p = argparse.ArgumentParser(prog="train.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variant", choices=sorted(VARIANTS), default="fusion_gpe_pair",
                   help="fusion / GPE configuration (default: the shipped fusion_gpe_pair)")
    p.add_argument("--out", default=None, help="run directory (default runs/<variant>)")
    p.add_argument("--resume", action="store_true", help="continue from the latest checkpoint in --out")
    p.add_argument("--steps", type=int, default=12000, help="step budget (LR decays are fractions of it)")
    p.add_argument("--batch-size", type=int, default=8,
                   help="view pairs per step (throughput is flat from 4 to 16 on 2 cores)")
    p.add_argument("--precision", choices=("auto", "bf16", "fp32"), default="fp32",
                   help="fp32 (default) | bf16: bf16 compute with fp32 master weights | auto: "
                        "bf16 where the CPU has AMX-BF16 or AVX512-BF16. Not for real runs yet: "
                        "on Debian's torch 1.13 the bf16 backward through the attention gives "
                        "backbone gradients 10x too large and nearly orthogonal to fp32's, and a "
                        "1500-step run got worse (MODEL_CARD.md)")
    p.add_argument("--dropout", type=float, default=0.1, help="residual/FFN dropout (official 0.1)")
    p.add_argument("--attention-dropout", type=float, default=0.0,
                   help="dropout on the attention maps (official 0.1; 0 by default: its masks "
                        "were 22%% of a 2-core training step)")
    p.add_argument("--init-from", default=None,
                   help="start a new run from these weights (an exported .pt such as "
                        "models/transfusion_pose.pt, or a training checkpoint; of another "
                        "--variant too: the single-view baseline from the fusion model drops "
                        "its GPE projection); ignored when --resume finds a checkpoint")
    p.add_argument("--ema", type=float, default=0.0,
                   help="exponential moving average of the weights (e.g. 0.999): validation, "
                        "best.pt and the exports use the average (0: off)")
    p.add_argument("--reuse", type=int, default=1,
                   help="show each rendered sample this many times (photometrically re-jittered "
                        "after the first), so rendering keeps up with training")
    p.add_argument("--benchmark", type=int, default=0, metavar="N",
                   help="time N steps of the old recipe (fp32, batch 4, all dropouts 0.1, "
                        "ConvTranspose) and N of this one (its data path included), print one "
                        "JSON line, exit")
    p.add_argument("--image-size", type=int, default=None,
                   help="crop size (official 256; default: the --init-from model's, else 128)")
    p.add_argument("--lr", type=float, default=None,
                   help="base learning rate (default 1e-3); with --resume it replaces the "
                        "checkpoint's (a warm restart), without it the checkpoint's is kept")
    p.add_argument("--decay-at", type=float, nargs="*", default=[0.5, 0.75],
                   help="fractions of --steps where the LR is multiplied by 0.1")
    p.add_argument("--warmup-steps", type=int, default=200, help="linear LR warm-up (from scratch)")
    p.add_argument("--gamma", type=float, default=10.0, help="epipolar field exponent")
    p.add_argument("--gpe-loss-weight", type=float, default=1.0)
    p.add_argument("--ohkm", type=int, default=0, metavar="K",
                   help="online hard keypoint mining: per view only the K hardest joints' heatmap "
                        "terms count in the training loss (official TOPK 8; 0: off, all joints); "
                        "validation always reports the plain loss")
    p.add_argument("--supervise-all-channels", action="store_true",
                   help="also supervise union channels 8/10/13 (thorax, upper_neck, head_top)")
    p.add_argument("--mirror", action="store_true",
                   help="show every other (sample, pass) of the synthetic stream mirrored left-right "
                        "(both views: the view of a mirrored world, mirror.py), so the sides are "
                        "learnt from the body; with --reuse 4 each sample is seen twice each way")
    p.add_argument("--gestures", type=float, default=0.0, metavar="RATE",
                   help="share of the synthetic poses whose arms take a held posture (crossed, "
                        "behind the back, phone, hands on hips, clasped: synth/pose.py GESTURES); "
                        "0: none, the stream of earlier runs")
    p.add_argument("--unbiased-targets", action="store_true",
                   help="centre each heatmap target's Gaussian at the joint's sub-cell position "
                        "(DARK), not at its rounded cell as the official code does (targets.py); "
                        "the validation pairs keep the official targets")
    p.add_argument("--scale-jitter", type=float, default=0.1,
                   help="crop side x U(1-s, 1+s), rendered by the sampler (no rotation)")
    p.add_argument("--shift-jitter", type=float, default=0.05,
                   help="crop centre + U(-t, t) x side, rendered by the sampler")
    p.add_argument("--sample-cache", default=None,
                   help="rendered-sample cache shared by runs (default runs/samples_seed<seed>_<size>; "
                        "'' disables)")
    p.add_argument("--d-model", type=int, default=256)
    p.add_argument("--heads", type=int, default=8)
    p.add_argument("--layers", type=int, default=3)
    p.add_argument("--ffn", type=int, default=1024)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2, help="torch.set_num_threads for the model")
    p.add_argument("--workers", type=int, default=1, help="data worker processes (0: in-process)")
    p.add_argument("--val-pairs", type=int, default=64)
    p.add_argument("--val-every", type=int, default=500)
    p.add_argument("--ckpt-every", type=int, default=250)
    p.add_argument("--export-every", type=int, default=1000,
                   help="model_latest.pt every N steps, each kept as exports/step_N.pt (0: off)")
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--cache-dir", default=None, help="validation-set cache (default: parent of --out)")
    p.add_argument("--no-progress", action="store_true", help="no tqdm bar (log files only)")
    d = p.add_argument_group("data sets (datasets.py)")
    d.add_argument("--dataset", choices=datasets.DATASETS, default="synth",
                   help="synth: the synthetic sampler; h36m: Human3.6M as H36M-Toolbox prepares "
                        "it (--root holds h36m/annot/h36m_{train,validation}.pkl and "
                        "h36m/images/); offline: rig.yaml + <camera>/<frame>.png + gt.json "
                        "folder(s) under --root")
    d.add_argument("--root", default=None, help="the data set's folder (h36m, offline)")
    d.add_argument("--val-root", default=None,
                   help="offline: held-out folder(s) to validate on (default: no validation)")
    d.add_argument("--protocol", default=None,
                   help="protocol YAML (default for h36m: config/protocols/h36m_paper.yaml); "
                        "its values are defaults that explicit flags override; a protocol "
                        "asking for what is not implemented is refused")
    d.add_argument("--epochs", type=float, default=None,
                   help="finite data sets: train this many epochs (sets --steps) with the LR "
                        "decays at --lr-decay-epochs")
    d.add_argument("--lr-decay-epochs", type=float, nargs="*", default=None,
                   help="epochs where the LR is multiplied by 0.1 (with --epochs)")
    d.add_argument("--init-backbone", default=None, metavar="FILE",
                   help="start the backbone (and, from TransPose-R-A3, the encoder and deconv "
                        "head) from a torchvision ResNet-50 state dict or a TransPose-R-A3 "
                        "checkpoint, by key name; shapes must match; unused keys are listed")
    return p




def data_sets(args, protocol):
    """(training set, validation set or None) of a finite --dataset, None for synth; with
    --epochs, args.steps and args.decay_at become the epoch schedule's steps."""
    if args.dataset == "synth":
        return None
    train_set, val_set = datasets.training_sets(args, protocol)
    print(f"train.py: {args.dataset}: {len(train_set)} training pairs"
          + (f", {len(val_set)} validation pairs" if val_set is not None else
             ", no validation set"), flush=True)
    if args.epochs:
        args.steps = math.ceil(args.epochs * len(train_set) / args.batch_size)
        args.decay_at = [e / args.epochs for e in (args.lr_decay_epochs or [])]
    return train_set, val_set


def data_loader(args, sets, step):
    """(training loader from `step` on, validation batch or None)."""
    if sets is None:
        val = train_data.validation_set(args, args.cache_dir) if args.val_every > 0 else None
        stream = train_data.PairStream(args, step)
    else:
        train_set, val_set = sets
        val = (train_data.dataset_validation_set(val_set, args, args.val_pairs)
               if val_set is not None and args.val_every > 0 else None)
        stream = train_data.DatasetStream(train_set, args, step)
    loader = torch.utils.data.DataLoader(stream, batch_size=None, num_workers=args.workers,
                                         persistent_workers=args.workers > 0)
    return loader, val


def check_args(args):
    """ValueError for flag combinations that would be ignored or cannot work."""
    if args.dataset != "synth" and not args.root:
        raise ValueError(f"--root: --dataset {args.dataset} needs the data set's folder")
    given = [f for f, v in (("--root", args.root), ("--val-root", args.val_root),
                            ("--epochs", args.epochs)) if v]
    if args.dataset == "synth" and given:
        raise ValueError(f"{', '.join(given)}: only with --dataset h36m or offline (the synthetic "
                         "stream is endless: --steps)")
    if args.mirror and args.dataset != "synth":
        raise ValueError("--mirror: only with --dataset synth (the synthetic stream)")
    if not 0.0 <= args.gestures <= 1.0:
        raise ValueError(f"--gestures: expected a share in [0, 1], got {args.gestures}")
    if args.gestures and args.dataset != "synth":
        raise ValueError("--gestures: only with --dataset synth (the synthetic stream)")
    if args.lr_decay_epochs and not args.epochs:
        raise ValueError("--lr-decay-epochs: needs --epochs (without it the decays are --decay-at "
                         "fractions of --steps)")
    if args.val_root and args.dataset != "offline":
        raise ValueError("--val-root: only with --dataset offline (h36m validates on the "
                         "protocol's test subjects)")
    if args.init_backbone and args.init_from:
        raise ValueError("--init-backbone: give either --init-from or --init-backbone, not both")
    if not 0 <= args.ohkm <= len(UNION_JOINTS):
        raise ValueError(f"--ohkm: expected 0 (off) to {len(UNION_JOINTS)} joints, got {args.ohkm}")
    if args.steps <= 0 or args.batch_size <= 0:
        raise ValueError("steps/batch-size: expected positive integers")
    if not 0 <= args.seed < train_data.VAL_SEED_BASE:
        raise ValueError(f"seed: training seeds must lie in [0, {train_data.VAL_SEED_BASE}) "
                         "(validation and benchmark rigs use the seeds above)")


def main(argv=None):
    args, protocol = datasets.parse_with_protocol(build_parser(), argv)
    check_args(args)
    if args.image_size is None:  # a fine-tune keeps the size its model was trained at
        args.image_size = (args.init_from and checkpoints.saved_image_size(args.init_from)) or 128
    variant = VARIANTS[args.variant]
    args.gpe_frame = variant["gpe_frame"]
    args.channels = len(UNION_JOINTS)
    args.out = args.out or os.path.join("runs", args.variant)
    args.cache_dir = args.cache_dir or os.path.dirname(os.path.abspath(args.out))
    if args.sample_cache is None and args.dataset == "synth":
        args.sample_cache = os.path.join(args.cache_dir, f"samples_seed{args.seed}_{args.image_size}_"
                                         f"j{args.scale_jitter:g}_{args.shift_jitter:g}"
                                         + (f"_g{args.gestures:g}" if args.gestures else ""))
    ckpt_dir = os.path.join(args.out, "checkpoints")
    os.makedirs(ckpt_dir, exist_ok=True)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)

    config = TransFusionConfig(image_size=args.image_size, d_model=args.d_model, heads=args.heads,
                               layers=args.layers, ffn=args.ffn, channels=args.channels,
                               fusion=variant["fusion"], gpe=variant["gpe"], dropout=args.dropout)
    args.precision, precision_note = resolve_precision(args.precision)
    print(f"train.py: precision {precision_note}; OpenBLAS core {blas_core()}", flush=True)
    if args.precision == "bf16" and args.benchmark <= 0:
        print("train.py: warning: bf16 training gradients disagree with fp32 (see --help); "
              "use it to measure speed, not to train a model", file=sys.stderr, flush=True)
    if args.benchmark > 0:
        return engine.benchmark(args, config)
    model = TransFusion(config)
    set_attention_dropout(model, args.attention_dropout)
    latest = checkpoints.checkpoint_paths(ckpt_dir)[-1:] if args.resume else []
    sets = data_sets(args, protocol)  # a finite data set fixes the step budget: before the LR schedule
    optimizer = torch.optim.Adam(model.parameters(), lr=args.lr or engine.DEFAULT_LR)
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, engine.lr_lambda_factory(args.steps, args.decay_at, args.warmup_steps))
    step, best, ck = 0, {"val_pck": -1.0, "step": -1}, None
    if latest:
        ck = checkpoints.load_checkpoint(latest[0])
        step, best = checkpoints.restore(ck, model, optimizer, scheduler)
        engine.resume_lr(optimizer, scheduler, step, args)
    else:
        checkpoints.initialise(model, args)
    ema = engine.Ema(model, args.ema) if args.ema > 0 else None
    if ema is not None and ck is not None and "ema" in ck:
        ema.model.load_state_dict(ck["ema"])
    loader, val = data_loader(args, sets, step)
    try:
        return engine.fit(args, model, optimizer, scheduler, step, best, ema, loader, val)
    finally:
        train_data.end_data_workers()


if __name__ == "__main__":
    sys.exit(main())
