"""bf16 training with fp32 master weights (oneDNN runs bf16 on AMX / AVX512-BF16 units).

Not torch.autocast: on CPU in torch 1.13 it fails in LayerNorm on mixed dtypes, and it casts
ConvTranspose2d to bf16, where a 16x16 input gives an 8x8 output (test_model.py pins both).
Instead a bf16 copy of the model computes the forward and backward pass:
  * the optimiser owns the fp32 master model; before each step its weights are copied into the
    bf16 copy, after the backward pass the bf16 gradients are copied back as fp32;
  * BatchNorm modules are shared (the same fp32 module objects in both models): the batch
    statistics and running averages stay fp32, gradients land on the master directly;
  * the deconvolution runs as phase convolutions (model.head_forward) in bf16;
  * the loss is computed in fp32 on the upcast outputs.
"""
import copy

import torch
import torch.nn as nn

from transfusion_pose.model import TransFusion

# Modules that stay fp32 and are shared between master and compute model.
FP32_MODULES = (nn.BatchNorm2d,)


class Bf16Compute:
    """compute = Bf16Compute(master); out = compute(images, rays) -> fp32 outputs;
    loss.backward(); compute.grads_to_master(); optimizer.step() (on master's parameters)."""

    def __init__(self, master):
        if not isinstance(master, TransFusion):
            raise ValueError(f"Bf16Compute: expected a TransFusion, got {type(master).__name__}")
        self.master = master
        model = copy.deepcopy(master).to(torch.bfloat16)
        for name, module in master.named_modules():
            if isinstance(module, FP32_MODULES):
                parent_name, _, child = name.rpartition(".")
                parent = model.get_submodule(parent_name) if parent_name else model
                setattr(parent, child, module)  # the very same fp32 module
        self.model = model
        self._pairs = []  # (master param, compute param) for the bf16 parameters
        own = dict(model.named_parameters())
        for name, p in master.named_parameters():
            q = own[name]
            if q is not p:
                self._pairs.append((p, q))
        self.sync_weights()

    def train(self, mode=True):
        self.master.train(mode)
        self.model.train(mode)
        return self

    @torch.no_grad()
    def sync_weights(self):
        for p, q in self._pairs:
            q.copy_(p)

    def __call__(self, images, rays):
        self.sync_weights()
        self.model.train(self.master.training)
        heatmaps, gpe_out = self.model(images.to(torch.bfloat16),
                                       None if rays is None else rays.to(torch.bfloat16))
        return heatmaps.float(), None if gpe_out is None else gpe_out.float()

    def grads_to_master(self):
        for p, q in self._pairs:
            if q.grad is None:
                p.grad = None
            else:
                p.grad = q.grad.float()
                q.grad = None
