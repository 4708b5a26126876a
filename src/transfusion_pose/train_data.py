"""Training data: the sample stream that train.py feeds the engine, one PairExample per view pair.

Every source (the synth PairSampler, Human3.6M, a user's offline recordings: datasets.py) gives
view dicts (image crop, camera, crop, joints in original pixels, visibility) that make_example
turns into network inputs, so crops, GPE rays and targets are made by one code path.
PairStream is the synthetic stream (rendered samples cached on disk, reused with photometric
jitter); DatasetStream walks a finite dataset in epochs. Both are pure functions of
(seed, step), so a resumed run sees the batches it would have seen.
"""
import dataclasses
import multiprocessing
import os
import signal
import time

import cv2
import numpy as np
import torch

from transfusion_pose import gpe as gpe_mod
from transfusion_pose import mirror
from transfusion_pose.crop import Crop
from transfusion_pose.model import preprocess_crops
from transfusion_pose.targets import heatmap_targets, supervised_channels

# Seed ranges: training rigs use seeds below VAL_SEED_BASE, validation pairs one fixed seed at
# VAL_SEED_BASE, benchmarks (evaluate.py) start at BENCHMARK_SEED_BASE: never the same rigs.
VAL_SEED_BASE = 1_000_000
BENCHMARK_SEED_BASE = 2_000_000


# ---------------------------------------------------------------------------------------------
# Samples -> network inputs


@dataclasses.dataclass
class PairExample:
    """One training pair, network-ready (numpy; V = 2 views)."""
    images: np.ndarray        # [2,3,S,S] float32 normalised BGR
    rays: np.ndarray          # [2,L,3] float32 GPE input (world or pair frame; zeros for 'none')
    rays_world: np.ndarray    # [2,L,3] float32 world-frame unit directions (epipolar field)
    centres: np.ndarray       # [2,3] float32 camera centres, metres
    target: np.ndarray        # [2,C,S/4,S/4] float32 heatmaps
    weight: np.ndarray        # [2,C] float32 target weights
    joints_crop: np.ndarray   # [2,C,2] float32 GT joints in crop pixels
    occluded: np.ndarray      # [2,C] bool, joint hidden by an occluder or the body


def sample_views(sample):
    """The two views of a PairSampler item, as dicts with image, camera, crop, joints, visible."""
    views = sample["views"] if isinstance(sample, dict) else sample
    if len(views) != 2:
        raise ValueError(f"sample: expected 2 views, got {len(views)}")
    out = []
    for v in views:
        missing = [k for k in ("image", "camera", "center", "side", "joints_2d", "visible") if k not in v]
        if missing:
            raise ValueError(f"sample: view lacks {missing}")
        out.append(dict(image=np.asarray(v["image"]), camera=v["camera"],
                        crop=(np.asarray(v["center"], np.float64), float(v["side"])),
                        joints_image=np.asarray(v["joints_2d"], np.float64),
                        visible=np.asarray(v["visible"], bool)))
    return out


def make_example(views, image_size, gpe_frame, supervised, unbiased_targets=False):
    """PairExample from two views (crop jitter is the sampler's: it renders the jittered crop
    itself, so no black borders appear). A view may carry `joint_weight` [C] (a data set's
    joints_vis, the official target weight); synthetic views supervise every joint in the crop."""
    images, crops, cams = [], [], []
    for v in views:
        image = v["image"]
        crop = v["crop"] if isinstance(v["crop"], Crop) else Crop(v["crop"][0], v["crop"][1], image_size)
        if image.shape[:2] != (image_size, image_size):
            raise ValueError(f"image_size: sampler crops are {image.shape[:2]}, expected {image_size}")
        images.append(image)
        crops.append(crop)
        cams.append(v["camera"])
    rays_world = np.stack([gpe_mod.crop_rays(c, k, frame="world") for c, k in zip(cams, crops)])
    if gpe_frame == "pair":
        rot = gpe_mod.pair_frame(cams[0], cams[1])
        rays = np.stack([gpe_mod.crop_rays(c, k, frame="pair", pair_rotation=rot)
                         for c, k in zip(cams, crops)])
    elif gpe_frame == "world":
        rays = rays_world
    else:
        rays = np.zeros_like(rays_world)
    targets, weights, joints_crop, occluded = [], [], [], []
    for v, crop in zip(views, crops):
        jc = crop.to_crop(v["joints_image"])
        t, w = heatmap_targets(jc, image_size, supervised=supervised,
                               joint_weight=v.get("joint_weight"), unbiased=unbiased_targets)
        targets.append(t)
        weights.append(w)
        joints_crop.append(jc.astype(np.float32))
        occluded.append(~v["visible"])
    return PairExample(
        images=preprocess_crops(images).numpy(),
        rays=rays.astype(np.float32), rays_world=rays_world.astype(np.float32),
        centres=np.stack([np.asarray(c.C, np.float32).reshape(3) for c in cams]),
        target=np.stack(targets), weight=np.stack(weights),
        joints_crop=np.stack(joints_crop), occluded=np.stack(occluded))


def collate(examples):
    """list[PairExample] -> dict of batched torch tensors."""
    return {f.name: torch.from_numpy(np.stack([getattr(e, f.name) for e in examples]))
            for f in dataclasses.fields(PairExample)}


def make_sampler(seed, image_size, **kwargs):
    from transfusion_pose.synth.sample import PairSampler  # heavy import only when needed
    return PairSampler(seed, image_size=image_size, **kwargs)


class SampleCache:
    """Rendered samples on disk, keyed by (sampler seed, index): variants trained later reuse the
    exact pairs the first run rendered (same data, and rendering is ~40% of a step's CPU).

    A sample is a pure function of (seed, index), so a cache hit equals a fresh render. A lock
    file marks a sample being rendered by another run; stale locks (> 120 s) are ignored.
    """

    LOCK_TIMEOUT_S = 120.0

    def __init__(self, directory, sampler):
        self.dir = directory
        self.sampler = sampler
        if directory:
            os.makedirs(directory, exist_ok=True)

    def _path(self, i):
        return os.path.join(self.dir, f"{i // 1000:05d}", f"{i:08d}.npz")

    def get(self, i):
        if not self.dir:
            return self.sampler.sample(i)
        path = self._path(i)
        lock = path + ".lock"
        deadline = time.time() + self.LOCK_TIMEOUT_S
        while True:
            if os.path.isfile(path):
                try:
                    return self.load(path)
                except Exception:  # a torn/corrupt file: render again
                    break
            os.makedirs(os.path.dirname(path), exist_ok=True)
            try:
                fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
                os.close(fd)
                break
            except FileExistsError:
                try:
                    stale = time.time() - os.path.getmtime(lock) > self.LOCK_TIMEOUT_S
                except OSError:
                    stale = False
                if stale or time.time() > deadline:
                    break
                time.sleep(0.2)
        try:
            sample = self.sampler.sample(i)
            self.save(path, sample)
        finally:
            if os.path.exists(lock):
                os.remove(lock)
        return sample

    @staticmethod
    def save(path, sample):
        arrays = {}
        for k, v in enumerate(sample["views"]):
            cam = v["camera"]
            ok, png = cv2.imencode(".png", v["image"])
            if not ok:
                raise ValueError(f"sample: view {k} image cannot be PNG-encoded")
            arrays.update({f"v{k}_png": png.reshape(-1), f"v{k}_center": v["center"],
                           f"v{k}_side": np.float64(v["side"]), f"v{k}_joints_2d": v["joints_2d"],
                           f"v{k}_visible": v["visible"], f"v{k}_K": cam.K, f"v{k}_D": cam.D,
                           f"v{k}_R": cam.R, f"v{k}_C": cam.C,
                           f"v{k}_wh": np.array([cam.width, cam.height]),
                           f"v{k}_meta": np.array([cam.name, cam.distortion_model])})
        arrays["joints_3d"] = sample["joints_3d"]
        tmp = path + ".tmp.npz"
        np.savez(tmp, **arrays)
        os.replace(tmp, path)

    @staticmethod
    def load(path):
        from transfusion_pose.camera_model import CameraModel
        with np.load(path) as z:
            views = []
            for k in range(2):
                name, model = (str(x) for x in z[f"v{k}_meta"])
                w, h = (int(x) for x in z[f"v{k}_wh"])
                cam = CameraModel(w, h, z[f"v{k}_K"], z[f"v{k}_D"], model, z[f"v{k}_R"],
                                  z[f"v{k}_C"], name)
                views.append({"image": cv2.imdecode(z[f"v{k}_png"], cv2.IMREAD_COLOR),
                              "camera": cam, "center": z[f"v{k}_center"],
                              "side": float(z[f"v{k}_side"]), "joints_2d": z[f"v{k}_joints_2d"],
                              "visible": z[f"v{k}_visible"]})
            return {"views": views, "joints_3d": z["joints_3d"]}


def reuse_schedule(slot, reuse, block):
    """Global sample slot -> (sample index, pass). Slots come in windows of block*reuse: each
    block of `block` rendered samples is shown `reuse` times, in a fresh order each pass, so a
    sample is rendered once and reused (rendering is the data path's cost) but never twice in a
    batch. reuse=1 is the identity (slot i -> sample i, pass 0)."""
    if reuse <= 1:
        return slot, 0
    window, within = divmod(slot, block * reuse)
    pass_, pos = divmod(within, block)
    order = np.random.default_rng([window, pass_, 7]).permutation(block)
    return window * block + int(order[pos]), pass_


def photometric_jitter(image, rng):
    """A reused crop seen anew: per-channel gain, brightness, gamma, sensor noise (uint8 BGR)."""
    x = image.astype(np.float32) / 255.0
    x = x ** rng.uniform(0.8, 1.25)
    x = x * rng.uniform(0.85, 1.15, 3) + rng.uniform(-0.06, 0.06)
    x = x + rng.normal(0.0, rng.uniform(0.0, 0.025), x.shape)
    return np.clip(x * 255.0 + 0.5, 0, 255).astype(np.uint8)


def reused_sample(cache, index, pass_, mirrored=False):
    """robust_sample, with the views photometrically re-jittered on passes after the first, and
    mirrored left-right (mirror.py) when asked."""
    sample = robust_sample(cache, index)
    if mirrored:
        sample = mirror.mirror_sample(sample)
    if pass_ == 0:
        return sample
    rng = np.random.default_rng([index, pass_, 11])
    views = [dict(v, image=photometric_jitter(v["image"], rng)) for v in sample["views"]]
    return dict(sample, views=views)


def is_mirrored(index, pass_):
    """--mirror: which (sample, pass) is shown mirrored; alternating, so with an even --reuse
    each sample is seen as often each way."""
    return (index + pass_) % 2 == 1


class PairStream(torch.utils.data.IterableDataset):
    """Batches from step `start_step` on: batch s holds slots s*B .. s*B+B-1 (reuse_schedule maps
    a slot to a sample of the training sampler), so the stream (and a resumed run's) is a pure
    function of (seed, step); with several workers, worker w makes the batches s = w mod W (the
    DataLoader interleaves them in order)."""

    def __init__(self, args, start_step):
        super().__init__()
        self.args = args
        self.start_step = start_step

    def __iter__(self):
        a = self.args
        info = torch.utils.data.get_worker_info()
        wid, nworkers = (0, 1) if info is None else (info.id, info.num_workers)
        if info is not None:
            # Ctrl-C (or a kill of the process group, pkill -f) reaches the workers too: only the
            # main process checkpoints and stops, and it ends the workers itself.
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            torch.set_num_threads(1)
            try:  # the renderer's many tiny BLAS calls crawl with a threaded OpenBLAS when loaded
                from transfusion_pose.synth.runtime import limit_blas_threads
                limit_blas_threads(1)
            except ImportError:
                pass
        cv2.setNumThreads(1)
        sampler = make_sampler(a.seed, a.image_size, scale_jitter=a.scale_jitter,
                               shift_jitter=a.shift_jitter,
                               gesture_rate=getattr(a, "gestures", 0.0))
        cache = SampleCache(a.sample_cache, sampler)
        supervised = supervised_channels(a.channels, a.supervise_all_channels)
        reuse = getattr(a, "reuse", 1)
        unbiased = getattr(a, "unbiased_targets", False)
        step = self.start_step + wid
        while True:
            batch = []
            for k in range(a.batch_size):
                index, pass_ = reuse_schedule(step * a.batch_size + k, reuse, REUSE_BLOCK)
                mirrored = a.mirror and is_mirrored(index, pass_)
                batch.append(make_example(sample_views(reused_sample(cache, index, pass_, mirrored)),
                                          a.image_size, a.gpe_frame, supervised, unbiased))
            yield collate(batch)
            step += nworkers


def end_data_workers():
    """End this process's data workers before it exits. After a stop with validation on, the
    main process returned but never exited: multiprocessing's exit handler terminates its
    children and then joins them, and the worker, which ignores SIGTERM (see PairStream), was
    still alive (also after a gc.collect()). A worker holds nothing a resumed run does not
    rebuild (a sample it was rendering leaves a lock that goes stale), so it is killed."""
    for proc in multiprocessing.active_children():
        proc.kill()
        proc.join()


# Samples per reuse block: a reused sample comes back ~REUSE_BLOCK samples later.
REUSE_BLOCK = 512


# Stand-in indices for samples the sampler cannot make (far beyond any step budget).
SUBSTITUTE_OFFSET = 100_000_000


def robust_sample(cache, index, tries=5):
    """cache.get(index), or, where the sampler raises ValueError for that index (e.g. a pose
    whose root ends up behind a camera), the first of index + k*SUBSTITUTE_OFFSET that works:
    deterministic, so every run and variant gets the same substitute."""
    for k in range(tries):
        try:
            return cache.get(index + k * SUBSTITUTE_OFFSET)
        except ValueError as exc:
            print(f"sample {index + k * SUBSTITUTE_OFFSET}: {exc}; using a substitute", flush=True)
    raise ValueError(f"sample: {tries} substitutes of index {index} failed")


def validation_set(args, cache_dir):
    """The fixed held-out pairs (seed VAL_SEED_BASE, no crop jitter), cached as npz and shared by
    all variants. Cached per GPE frame since the GPE input rays differ; the images are identical."""
    os.makedirs(cache_dir, exist_ok=True)
    sup = "all" if args.supervise_all_channels else "17"
    path = os.path.join(cache_dir, f"val_{args.val_pairs}_{args.image_size}_{args.gpe_frame}_{sup}.npz")
    if os.path.isfile(path):
        with np.load(path) as z:
            return {k: torch.from_numpy(z[k]) for k in z.files}
    sampler = make_sampler(VAL_SEED_BASE, args.image_size, scale_jitter=0.0, shift_jitter=0.0)
    supervised = supervised_channels(args.channels, args.supervise_all_channels)
    from tqdm import tqdm
    examples = [make_example(sample_views(robust_sample(SampleCache(None, sampler), i)),
                             args.image_size, args.gpe_frame, supervised)
                for i in tqdm(range(args.val_pairs), desc="validation pairs", leave=False,
                              disable=getattr(args, "no_progress", False))]
    batch = collate(examples)
    tmp = path + ".tmp.npz"
    np.savez_compressed(tmp, **{k: v.numpy() for k, v in batch.items()})
    os.replace(tmp, path)
    return batch


# ---------------------------------------------------------------------------------------------
# Finite data sets (datasets.py)


class DatasetStream(torch.utils.data.IterableDataset):
    """Batches of a finite data set (datasets.H36MToolboxPairs, datasets.OfflinePairs) from step
    `start_step` on: epoch e shows every item once in the order permutation([seed, e]), so the
    stream (and a resumed run's) is a pure function of (seed, step), as PairStream's."""

    def __init__(self, dataset, args, start_step):
        super().__init__()
        if len(dataset) == 0:
            raise ValueError(f"--root: the data set {dataset!r} holds no view pairs")
        self.dataset, self.args, self.start_step = dataset, args, start_step
        self._order = (None, None)  # (epoch, permutation): one shuffle per epoch, not per item

    def item(self, slot):
        """Global sample slot -> data set index (epoch-wise shuffled)."""
        n = len(self.dataset)
        epoch, pos = divmod(slot, n)
        if self._order[0] != epoch:
            self._order = (epoch, np.random.default_rng([self.args.seed, epoch, 13]).permutation(n))
        return int(self._order[1][pos])

    def __iter__(self):
        a = self.args
        info = torch.utils.data.get_worker_info()
        wid, nworkers = (0, 1) if info is None else (info.id, info.num_workers)
        if info is not None:  # as PairStream: only the main process handles signals
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            torch.set_num_threads(1)
        cv2.setNumThreads(1)
        supervised = supervised_channels(a.channels, a.supervise_all_channels)
        unbiased = getattr(a, "unbiased_targets", False)
        step = self.start_step + wid
        while True:
            yield collate([make_example(self.dataset.views(self.item(step * a.batch_size + k)),
                                        a.image_size, a.gpe_frame, supervised, unbiased)
                           for k in range(a.batch_size)])
            step += nworkers


def dataset_validation_set(dataset, args, limit):
    """The first `limit` pairs of a held-out data set (every len/limit-th), one batch dict."""
    supervised = supervised_channels(args.channels, args.supervise_all_channels)
    n = len(dataset)
    if n == 0:
        raise ValueError(f"validation: the data set {dataset!r} holds no view pairs")
    picks = np.unique(np.linspace(0, n - 1, min(limit, n)).round().astype(int))
    return collate([make_example(dataset.views(int(i)), args.image_size, args.gpe_frame,
                                 supervised) for i in picks])
