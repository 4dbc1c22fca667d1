"""FlatAdam against torch.optim.Adam(foreach=True) + clip_grad_norm_, bit for bit."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

from star.learning.actor import mlp
from star.learning.flat_adam import FlatAdam


def _model(seed: int) -> tuple[nn.Sequential, nn.Parameter]:
    torch.manual_seed(seed)
    # widths with vector tails (7, 13) so the flat buffer's lanes fall elsewhere
    return mlp(5, 13, 7, 0.5), nn.Parameter(torch.full((7,), -1.0))


def _groups(net: nn.Module, log_std: nn.Parameter) -> list[dict]:
    return [
        {"params": list(net.parameters()), "lr": 3e-3, "scale": 1.0},
        {"params": [log_std], "lr": 3e-2, "scale": 10.0},
    ]


def _step(net, log_std, opt, x, y, clip: float) -> None:
    opt.zero_grad()
    loss = ((net(x) - y) / log_std.exp()).pow(2).mean() + log_std.sum()
    loss.backward()
    params = list(net.parameters()) + [log_std]
    if isinstance(opt, FlatAdam):
        opt.clip_grad_norm_(params, clip)
    else:
        nn.utils.clip_grad_norm_(params, clip)
    opt.step()


def _same(a: nn.Module, b: nn.Module) -> bool:
    return all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters(), strict=True))


def _pair(seed: int = 0):
    net_t, ls_t = _model(seed)
    net_f, ls_f = copy.deepcopy(net_t), copy.deepcopy(ls_t)
    torch_opt = torch.optim.Adam(_groups(net_t, ls_t), eps=1e-5, foreach=True)
    flat_opt = FlatAdam(_groups(net_f, ls_f), eps=1e-5)
    return (net_t, ls_t, torch_opt), (net_f, ls_f, flat_opt)


def _data(i: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(100 + i)
    return torch.randn(64, 5, generator=g), 3 * torch.randn(64, 7, generator=g)


def test_same_numbers_as_torch_adam_every_step() -> None:
    (net_t, ls_t, opt_t), (net_f, ls_f, opt_f) = _pair()
    for i in range(60):
        x, y = _data(i)
        # clip at 0.5 (it binds) for the first half, at 1e6 (it does not) after
        clip = 0.5 if i < 30 else 1e6
        if i == 20:  # the KL-adaptive rate changes lr between steps
            for opt in (opt_t, opt_f):
                for g in opt.param_groups:
                    g["lr"] = g["lr"] / 1.5
        _step(net_t, ls_t, opt_t, x, y, clip)
        _step(net_f, ls_f, opt_f, x, y, clip)
        assert _same(net_t, net_f) and torch.equal(ls_t, ls_f), f"step {i}"
        assert all(
            torch.equal(p.grad, q.grad)
            for p, q in zip(net_t.parameters(), net_f.parameters(), strict=True)
        )


def test_the_flat_buffer_is_what_is_trained() -> None:
    _, (net, ls, opt) = _pair()
    before = [p.detach().clone() for p in net.parameters()]
    _step(net, ls, opt, *_data(0), clip=1.0)
    assert all(not torch.equal(p, b) for p, b in zip(net.parameters(), before, strict=True))
    # load_state_dict writes through the views into the flat buffer
    net.load_state_dict({k: torch.zeros_like(v) for k, v in net.state_dict().items()})
    assert float(opt._flat[0][0].abs().sum()) == 0.0


@pytest.mark.parametrize("direction", ["torch->flat", "flat->torch"])
def test_state_dict_moves_between_torch_adam_and_flat_adam(direction: str) -> None:
    (net_t, ls_t, opt_t), (net_f, ls_f, opt_f) = _pair()
    src, dst = ((net_t, ls_t, opt_t), (net_f, ls_f, opt_f))
    if direction == "flat->torch":
        src, dst = dst, src
    for i in range(5):
        _step(*src, *_data(i), clip=0.5)
    # dst takes src's weights and optimiser state, then both go on and must agree
    dst[0].load_state_dict(src[0].state_dict())
    with torch.no_grad():
        dst[1].copy_(src[1])
    dst[2].load_state_dict(copy.deepcopy(src[2].state_dict()))
    for i in range(5, 15):
        _step(*src, *_data(i), clip=0.5)
        _step(*dst, *_data(i), clip=0.5)
        assert _same(src[0], dst[0]) and torch.equal(src[1], dst[1]), f"step {i}"
    assert dst[2].param_groups[1]["scale"] == 10.0


def test_fresh_state_dict_loads_into_a_fresh_optimiser() -> None:
    _, (_, _, opt) = _pair()
    sd = opt.state_dict()
    assert sd["state"] == {} and [g["params"] for g in sd["param_groups"]] == [
        list(range(10)),
        [10],
    ]
    _, (_, _, other) = _pair(1)
    other.load_state_dict(sd)
    assert other.steps == 0


def test_bad_groups_and_bad_state_say_what_is_wrong() -> None:
    net, ls = _model(0)
    with pytest.raises(ValueError, match="each parameter one group"):
        FlatAdam([{"params": [ls], "lr": 1e-3}, {"params": [ls], "lr": 1e-3}])
    with pytest.raises(ValueError, match="every group needs parameters"):
        FlatAdam([{"params": [], "lr": 1e-3}])
    (net_t, ls_t, opt_t), (net_f, ls_f, opt_f) = _pair()
    _step(net_t, ls_t, opt_t, *_data(0), clip=1.0)
    sd = opt_t.state_dict()
    one_group = {**sd, "param_groups": sd["param_groups"][:1]}
    with pytest.raises(ValueError, match="other parameter groups"):
        opt_f.load_state_dict(one_group)
    amsgrad = copy.deepcopy(sd)
    amsgrad["param_groups"][0]["amsgrad"] = True
    with pytest.raises(ValueError, match="another Adam variant"):
        opt_f.load_state_dict(amsgrad)
    wrong_shape = copy.deepcopy(sd)
    wrong_shape["state"][0]["exp_avg"] = torch.zeros(3)
    with pytest.raises(ValueError, match="shape"):
        opt_f.load_state_dict(wrong_shape)


def test_a_gradient_replaced_behind_its_back_is_an_error() -> None:
    _, (net, ls, opt) = _pair()
    _step(net, ls, opt, *_data(0), clip=1.0)
    net.zero_grad()  # sets every .grad to None: the next backward would escape the buffer
    loss = net(_data(1)[0]).sum()
    loss.backward()
    with pytest.raises(RuntimeError, match="grad was replaced"):
        opt.step()
