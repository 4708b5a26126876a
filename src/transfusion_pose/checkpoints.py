"""Checkpoints of a training run: save / load / resume, and the weights a new run starts from
(--init-from: an exported model or a checkpoint of this architecture, any variant;
--init-backbone: a torchvision ResNet-50 or TransPose-R-A3 file, by key name).

A checkpoint (runs/<variant>/checkpoints/step_*.pt) is a dict step, model, optimizer,
scheduler, best, config, args, torch_rng and, with --ema, ema: the long run resumes from such
files, so its keys are kept as they are.
"""
import argparse
import glob
import os
import shutil
import re

import torch

def checkpoint_paths(ckpt_dir):
    def step_of(p):
        return int(re.search(r"step_(\d+)\.pt$", p).group(1))
    return sorted(glob.glob(os.path.join(ckpt_dir, "step_*.pt")), key=step_of)


def checkpoint_path(ckpt_dir, step):
    return os.path.join(ckpt_dir, f"step_{step:07d}.pt")


def step_export_path(run, step):
    """Where a run keeps its export of `step` (every --export-every steps; model_latest.pt moves on,
    the checkpoints rotate, this stays for whoever scores the run later)."""
    return os.path.join(run, "exports", f"step_{step:07d}.pt")


def copy_atomic(src, path):
    shutil.copyfile(src, path + ".tmp")
    os.replace(path + ".tmp", path)  # a reader never sees half a file


def atomic_save(obj, path):
    tmp = path + ".tmp"
    torch.save(obj, tmp)
    os.replace(tmp, path)  # a kill mid-write leaves the previous file intact


def save_checkpoint(path, model, optimizer, scheduler, step, best, args, keep=3, ema=None):
    state = {"step": step, "model": model.state_dict(), "optimizer": optimizer.state_dict(),
             "scheduler": scheduler.state_dict(), "best": best,
             "config": model.config.to_dict(), "args": vars(args),
             "torch_rng": torch.get_rng_state()}
    if ema is not None:
        state["ema"] = ema.model.state_dict()
    atomic_save(state, path)
    ckpts = checkpoint_paths(os.path.dirname(path))
    for old in ckpts[:-keep]:
        os.remove(old)


def load_checkpoint(path):
    if not os.path.isfile(path):
        raise ValueError(f"resume: checkpoint {path} does not exist")
    return torch.load(path, map_location="cpu")


def restore(ck, model, optimizer, scheduler):
    """Put a loaded checkpoint back: weights, optimizer, scheduler, torch RNG. -> (step, best).
    The architecture must be the checkpoint's."""
    config = model.config.to_dict()
    if ck["config"] != config:
        raise ValueError(f"resume: checkpoint config {ck['config']} differs from {config}")
    model.load_state_dict(ck["model"])
    optimizer.load_state_dict(ck["optimizer"])
    scheduler.load_state_dict(ck["scheduler"])
    torch.set_rng_state(ck["torch_rng"])
    return ck["step"], ck["best"]


def initialise(model, args):
    """The weights a new run starts from: --init-from (this architecture, strict; from another
    variant the weights it shares, the others reported), or --init-backbone (by key name,
    reported), or the model's own initialisation."""
    if args.init_from:
        state, dropped, fresh = carry_over(init_state(args.init_from, model.config), model)
        model.load_state_dict(state, strict=not fresh)
        print(f"initialised from {args.init_from}", flush=True)
        if dropped or fresh:
            print(f"init-from: another variant: not used {sorted(dropped)}; left at their "
                  f"initialisation {sorted(fresh)}", flush=True)
    elif args.init_backbone:
        state, report = backbone_state(args.init_backbone, model)
        model.load_state_dict(state, strict=False)
        for line in backbone_report(args.init_backbone, report):
            print(line, flush=True)


# What a variant (train.VARIANTS) changes: the cross-view attention and the GPE. Every other
# weight means the same in all variants, so a run of one may start from a model of another.
VARIANT_KEYS = ("fusion", "gpe")


def saved_image_size(path):
    """The crop size a model was trained at: an exported archive's metadata, else a checkpoint's
    config; None when the file says nothing (or is missing)."""
    from transfusion_pose.export import read_metadata
    meta = read_metadata(path)
    if meta is not None:
        return int(meta["image_size"])
    if not os.path.isfile(path):
        return None
    obj = torch.load(path, map_location="cpu")
    size = obj.get("config", {}).get("image_size") if isinstance(obj, dict) else None
    return None if size is None else int(size)


def init_state(path, config):
    """Weights to start a run from: an exported TorchScript model (models/transfusion_pose.pt)
    or a training checkpoint / best.pt. The architecture must match; dropout, the variant
    (carry_over then fits the weights to the run's model) and the crop size may differ: no
    learnt weight depends on the size (the frozen sine position encoding is made for the new
    token grid), so a run at a larger input starts from a model trained at a smaller one."""
    if not os.path.isfile(path):
        raise ValueError(f"init-from: {path} does not exist")
    import zipfile
    scripted = zipfile.is_zipfile(path) and any(
        n.endswith("/constants.pkl") for n in zipfile.ZipFile(path).namelist())
    obj = None if scripted else torch.load(path, map_location="cpu")
    if isinstance(obj, dict) and "model" in obj:
        state, saved = obj["model"], obj.get("config", {})
    else:
        from transfusion_pose.export import load_eager_from_export
        eager = load_eager_from_export(path)
        state, saved = eager.state_dict(), eager.config.to_dict()
    ignore = ("dropout", "attention", "image_size") + VARIANT_KEYS
    mine = {k: v for k, v in config.to_dict().items() if k not in ignore}
    theirs = {k: v for k, v in saved.items() if k not in ignore}
    if theirs and theirs != mine:
        diff = {k: (theirs.get(k), mine.get(k)) for k in mine if theirs.get(k) != mine.get(k)}
        raise ValueError(f"init-from: {path} has another architecture (saved, this run): {diff}")
    if saved.get("image_size", config.image_size) != config.image_size:
        from transfusion_pose.model import sine_position_embedding
        # the frozen position encoding is the sine of the token grid: the new grid's
        state = {**state, "pos_embedding": sine_position_embedding(config.tokens_per_side,
                                                                   config.d_model)}
        print(f"init-from: {path} was trained on {saved['image_size']}-px crops, this run "
              f"takes {config.image_size} px", flush=True)
    return state


def carry_over(state, model):
    """`state` fitted to `model` when it comes from another variant: -> (state, dropped keys,
    fresh keys). E.g. the single-view baseline from the fusion model drops the GPE projection
    (pos_3d_linear); the reverse leaves it at its initialisation. Shapes were checked by
    init_state's architecture comparison."""
    mine = model.state_dict()
    dropped = [k for k in state if k not in mine]
    fresh = [k for k in mine if k not in state]
    return {k: v for k, v in state.items() if k in mine}, dropped, fresh


def export_model(model, args, path, step, metrics):
    """TorchScript export of `model` (atomic), its provenance naming the run and its data."""
    from transfusion_pose.export import export_torchscript
    dataset = getattr(args, "dataset", "synth")  # runs from before --dataset: synthetic
    data = ("synth PairSampler random rigs" if dataset == "synth" else
            f"{dataset} data set {getattr(args, 'root', '')}")
    provenance = {"variant": args.variant, "step": step, "trained_by": "transfusion_pose.train",
                  "data": data, **{k: round(v, 5) for k, v in metrics.items()}}
    tmp = path + ".tmp.pt"
    export_torchscript(model, model.config, tmp, gpe_frame=args.gpe_frame, provenance=provenance)
    os.replace(tmp, path)


def export_checkpoint(ck_path, path, metrics=None):
    """The export the run made at a checkpoint's step (its EMA weights where it kept them, as the
    run exports), for an export overwritten before anyone copied it. -> the step."""
    from transfusion_pose.model import TransFusion, TransFusionConfig
    ck = load_checkpoint(ck_path)
    model = TransFusion(TransFusionConfig.from_dict(ck["config"]))
    model.load_state_dict(ck["ema"] if "ema" in ck else ck["model"])
    export_model(model.eval(), argparse.Namespace(**ck["args"]), path, ck["step"], metrics or {})
    return ck["step"]



# Keys a backbone file shares by name with this architecture but that are not a backbone: the
# TransPose head predicts COCO's 17 joints (ours 20 union channels) and its 2-D sine embedding is
# computed for its own token grid (ours is recomputed). Never loaded, always listed.
TASK_SPECIFIC_PREFIXES = ("final_layer.", "pos_embedding")
# The ResNet stem and stages TransFusion keeps (TransPose-R cuts ResNet-50 after layer2).
BACKBONE_PREFIXES = ("conv1.", "bn1.", "layer1.", "layer2.")


def _state_dict_of(obj, path):
    """The tensor dict inside a file: a bare state dict, or one under 'state_dict' / 'model'
    (TransPose and most trainers), with DataParallel's 'module.' prefix removed."""
    for key in ("state_dict", "model"):
        if isinstance(obj, dict) and isinstance(obj.get(key), dict):
            obj = obj[key]
            break
    if not isinstance(obj, dict) or not obj or not all(torch.is_tensor(v) for v in obj.values()):
        raise ValueError(f"init-backbone: {path} holds no state dict of tensors")
    return {k[len("module."):] if k.startswith("module.") else k: v for k, v in obj.items()}


def backbone_state(path, model):
    """Map a torchvision ResNet-50 state dict or a TransPose-R-A3 checkpoint onto `model` by key
    name. Returns (state to load with strict=False, report) with report = {"source": layout,
    "loaded": [keys], "unused": [file keys this architecture does not use], "fresh": [model
    keys left at their initialisation]}. Shapes must match: a mismatch raises ValueError naming
    every mismatched key; a backbone key of the model missing from the file is an error too."""
    if not os.path.isfile(path):
        raise ValueError(f"init-backbone: {path} does not exist")
    theirs = _state_dict_of(torch.load(path, map_location="cpu"), path)
    mine = model.state_dict()
    source = "transpose" if any(k.startswith(("reduce.", "global_encoder.")) for k in theirs) \
        else "torchvision"
    loaded, unused, mismatched = {}, [], []
    for key, value in theirs.items():
        if key not in mine or key.startswith(TASK_SPECIFIC_PREFIXES):
            unused.append(key)
        elif tuple(value.shape) != tuple(mine[key].shape):
            mismatched.append(f"{key} {tuple(value.shape)} (this model {tuple(mine[key].shape)})")
        else:
            loaded[key] = value.to(mine[key].dtype)
    if mismatched:
        raise ValueError(f"init-backbone: {path}: {len(mismatched)} keys have other shapes: "
                         + "; ".join(mismatched))
    missing = [k for k in mine if k.startswith(BACKBONE_PREFIXES) and k not in loaded]
    if missing:
        raise ValueError(f"init-backbone: {path} ({source} layout) lacks backbone keys: "
                         + ", ".join(missing))
    fresh = [k for k in mine if k not in loaded]
    return loaded, {"source": source, "loaded": sorted(loaded), "unused": unused, "fresh": fresh}


def backbone_report(path, report):
    """The lines train.py prints: what was loaded, and every file key left unused, by name."""
    lines = [f"init-backbone: {path} ({report['source']} layout): {len(report['loaded'])} keys "
             f"loaded, {len(report['fresh'])} model keys keep their initialisation"]
    if report["unused"]:
        lines.append(f"init-backbone: {len(report['unused'])} keys of the file are not used by "
                     "this architecture: " + ", ".join(report["unused"]))
    return lines
