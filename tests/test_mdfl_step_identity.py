"""MDFL's training-speed changes keep the arithmetic: each is checked bit for bit against the form
it replaced, and by the work it removes."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from vprbench.methods.mdfl import MDFL
from vprbench.methods.mdfl.capsules import VladCapsuleLayer, squash
from vprbench.methods.mdfl.objective import as_training_tensors
from vprbench.methods.mdfl.trainer import Trainer

ROUTE = VladCapsuleLayer.route


def reference_route(layer: VladCapsuleLayer, r: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Dynamic routing as first written: ``b_ik = 0``, then softmax, Eq. 5 and the agreement update
    on every iteration (the uniform first assignment included)."""
    logits = r.new_zeros(r.shape[:3])
    for it in range(layer.routing_iters):
        q = torch.softmax(logits, dim=2)
        v = squash((q.unsqueeze(-1) * r).sum(0), layer.squash_kind)
        if it + 1 < layer.routing_iters:
            logits = logits + (r * v).sum(-1)
    return v, q


def _route_and_grad(route, layer: VladCapsuleLayer, r: torch.Tensor, seed: int = 0):
    """``v``, ``q`` and the gradient at ``r`` of a fixed random function of both."""
    r = r.detach().clone().requires_grad_()
    v, q = route(layer, r)
    gen = torch.Generator().manual_seed(seed)
    ((v * torch.randn(v.shape, generator=gen)).sum() + (q * torch.randn(q.shape, generator=gen)).sum()).backward()
    return v.detach(), q.detach(), r.grad


@pytest.mark.parametrize("n_capsules,iters", [(16, 3), (4, 2), (16, 1), (5, 3)])  # 5: not a power of two
def test_routing_is_bit_identical_to_the_reference(n_capsules, iters):
    torch.manual_seed(1)
    layer = VladCapsuleLayer(n_inputs=32, d_in=8, n_capsules=n_capsules, d_out=16, routing_iters=iters)
    r = torch.randn(32, 6, n_capsules, 16)
    new = _route_and_grad(VladCapsuleLayer.route, layer, r)
    ref = _route_and_grad(reference_route, layer, r)
    for name, a, b in zip(("v", "q", "grad r"), new, ref):
        assert torch.equal(a, b), name


class _CountFullProducts(TorchDispatchMode):
    """Counts element-wise products whose result has ``numel`` elements (the routing's
    ``(N, B, K, D)`` residual size)."""

    def __init__(self, numel: int) -> None:
        super().__init__()
        self.numel, self.count = numel, 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        if func.overloadpacket is torch.ops.aten.mul and isinstance(out, torch.Tensor) and out.numel() == self.numel:
            self.count += 1
        return out


def test_the_uniform_first_iteration_builds_no_residual_sized_product():
    """3 iterations, forward and backward: 12 products the size of ``r`` (the reference builds 14:
    ``Q·r`` of the uniform start and its backward)."""
    layer = VladCapsuleLayer(n_inputs=32, d_in=8, n_capsules=16, d_out=16, routing_iters=3)
    r = torch.randn(32, 6, 16, 16, requires_grad=True)
    with _CountFullProducts(r.numel()) as counter:
        v, _ = layer.route(r)
        v.sum().backward()
    assert counter.count == 12


def _in_place_after_norms(net: torch.nn.Module) -> None:
    """The reference trunks: every LeakyReLU in place (after InstanceNorm too), as first written."""
    for m in net.modules():
        if isinstance(m, torch.nn.LeakyReLU):
            m.inplace = True


def test_the_stem_backward_copies_nothing_the_size_of_its_instance_norm():
    """LeakyReLU after InstanceNorm is not in place: the norm's output is a view, and an in-place op
    on a view made the backward copy it (autograd's CopySlices: four full copies per pass)."""
    method = MDFL({}, seed=0)
    method._build(4)
    stem = method.net.encoder.stem
    x = torch.randn(8, 3, 64, 64).contiguous(memory_format=torch.channels_last)
    h = stem(x)  # conv, LeakyReLU, conv, InstanceNorm, LeakyReLU: (8, 64, 16, 16)
    size = h.numel()

    class Copies(TorchDispatchMode):
        count = 0

        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            out = func(*args, **(kwargs or {}))
            if func.overloadpacket in (torch.ops.aten.copy_, torch.ops.aten.clone, torch.ops.aten.new_empty_strided) \
                    and isinstance(out, torch.Tensor) and out.numel() == size:
                Copies.count += 1
            return out

    assert isinstance(stem[3], torch.nn.InstanceNorm2d) and h.shape == (8, 64, 16, 16)
    with Copies():
        h.sum().backward()
    assert Copies.count == 0


def test_training_steps_are_bit_identical_to_the_reference_forms(monkeypatch):
    """Three alternating steps of the default network (K = 16 capsules, InstanceNorm stem) on a
    fixed batch: the same losses and the same weights, every one of them, as with the reference
    routing and in-place LeakyReLU everywhere."""

    def train(reference: bool) -> tuple[list[dict[str, float]], dict[str, torch.Tensor]]:
        monkeypatch.setattr(VladCapsuleLayer, "route", reference_route if reference else ROUTE)
        method = MDFL({"batch_size": 32}, seed=0)
        method._build(4)
        if reference:
            _in_place_after_norms(method.net)
        trainer = Trainer(method.net, method.config, torch.device("cpu"))
        frames = np.random.default_rng(0).integers(0, 256, (32, 64, 64, 3), dtype=np.uint8)
        frames_t, labels_t = as_training_tensors(frames, np.arange(32) % 4)
        gen = torch.Generator().manual_seed(0)
        logs = [trainer.epoch(frames_t, labels_t, gen) for _ in range(3)]
        return logs, {k: v.clone() for k, v in method.net.state_dict().items()}

    new_logs, new_state = train(reference=False)
    ref_logs, ref_state = train(reference=True)
    assert new_logs == ref_logs
    assert new_state.keys() == ref_state.keys()
    for name in ref_state:
        assert torch.equal(new_state[name], ref_state[name]), name
