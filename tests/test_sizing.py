"""Memory-aware sizing (Algorithm 1, line 1)."""

import pytest

from star.hardware.sizing import (
    BudgetTooSmallError,
    actor_bytes,
    actor_params,
    layer_sizes,
    max_hidden_width,
    parse_budget,
)


@pytest.mark.parametrize(
    ("text", "n"),
    [
        ("32KiB", 32768),
        ("16KB", 16000),
        ("1MiB", 1 << 20),
        ("1MB", 10**6),
        ("4096", 4096),
        ("4096B", 4096),
        ("8kib", 8192),
        (" 2 KiB ", 2048),
        ("0.5KiB", 512),
        (300, 300),
    ],
)
def test_parse_budget(text, n):
    assert parse_budget(text) == n


@pytest.mark.parametrize("bad", ["", "32 KiBs", "-1", "0", "1.5B", "KiB", "12XB", 0])
def test_parse_budget_rejects(bad):
    with pytest.raises(ValueError):
        parse_budget(bad)


def test_param_count_matches_layers():
    # Panda: 14 inputs, 7 outputs; count weights and biases by hand for K = 3.
    assert layer_sizes(7, 3) == [(14, 3), (3, 3), (3, 3), (3, 3), (3, 7)]
    assert actor_params(7, 3) == 14 * 3 + 3 + 3 * (3 * 3 + 3) + 3 * 7 + 7
    for dof in (6, 7):
        for K in (1, 5, 48):
            assert actor_params(dof, K) == 3 * K * K + (2 * dof + 11) * K + dof
    assert actor_bytes(7, 48, "int16") * 2 == actor_bytes(7, 48, "fp32")


@pytest.mark.parametrize(
    ("budget", "dof", "prec", "K"),
    [
        ("32KiB", 7, "fp32", 48),
        ("8KiB", 6, "fp32", 22),
        ("16KiB", 7, "int16", 48),
        ("1MiB", 7, "fp32", 291),
    ],
)
def test_max_hidden_width_is_largest_fit(budget, dof, prec, K):
    M = parse_budget(budget)
    assert max_hidden_width(budget, dof, prec) == K
    assert actor_bytes(dof, K, prec) <= M < actor_bytes(dof, K + 1, prec)


def test_budget_too_small_states_minimum():
    need = actor_bytes(7, 1, "fp32")
    assert max_hidden_width(need, 7) == 1
    with pytest.raises(BudgetTooSmallError, match=f"minimum budget is {need} bytes"):
        max_hidden_width(need - 1, 7)


def test_unknown_precision():
    with pytest.raises(ValueError, match="precision"):
        max_hidden_width("32KiB", 7, "int8")
