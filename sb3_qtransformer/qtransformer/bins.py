"""Action discretization: scaled actions in [-1, 1] <-> bin indices in {0, ..., K - 1}, and the smooth
basis that lets neighbouring bins share what they learn (``bin_basis``)."""

import torch as th


def actions_to_bins(scaled_actions: th.Tensor, n_bins: int) -> th.Tensor:
    """Index of the uniform bin of [-1, 1] that holds each (scaled) action component.

    :param scaled_actions: actions rescaled to [-1, 1], shape (B, N)
    :param n_bins: number of bins per dimension
    :return: long tensor of bin indices, shape (B, N)
    """
    bins = th.floor((scaled_actions + 1.0) * (n_bins / 2.0)).long()
    return bins.clamp_(0, n_bins - 1)


def rbf_basis(n_bins: int, n_basis: int) -> th.Tensor:
    """(K, M) normalized Gaussian bumps over the bin centres: row k weighs M evenly spaced centres.

    ``Q(k) = sum_j c_j basis[k, j]`` interpolates M values ``c_j`` smoothly across the K bins, so one
    sample trains the Q-values of every bin near the one it took.
    """
    centres = th.linspace(-1.0, 1.0, n_basis)  # (M,)
    width = 2.0 / max(n_basis - 1, 1)
    bins = bins_to_actions(th.arange(n_bins), n_bins)  # (K,)
    bumps = th.exp(-0.5 * ((bins[:, None] - centres[None, :]) / width) ** 2)  # (K, M)
    bumps = bumps.masked_fill(bumps < 1e-6, 0.0)  # no denormal floats: CPU matmuls over them run ~10x slower
    return bumps / bumps.sum(dim=1, keepdim=True)


def bins_to_actions(bins: th.Tensor, n_bins: int) -> th.Tensor:
    """Centre of each bin, in [-1, 1]: ``-1 + (2k + 1) / K``.

    :param bins: bin indices, shape (B, N)
    :param n_bins: number of bins per dimension
    :return: float tensor of scaled actions, shape (B, N)
    """
    return (2.0 * bins.float() + 1.0) / n_bins - 1.0
