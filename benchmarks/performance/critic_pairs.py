"""The set critic's pair features: its contraction against the same sums written as products.

`SetValueNet._neighbourhood` contracts the radial basis [..., i, j, 8] with the pair terms
(1, direction x, direction y, closing speed) [..., i, j, 4] over j as batched 4 x 16 by
16 x 8 matmuls (an einsum without a gradient to take; with one, as here, the written
gradient of `_Neighbourhood`, whose forward is one batched matmul). The variant here
weights the basis by each term and sums over j under autograd. Both in one process, 2
threads, subnormals flushed as the stages do: the seconds of the features and their
gradient for --states team states of each --sizes team, their ratio, and the largest
difference of the features and of the gradient (the sums run in another order, so the
variant would change plans' digits). The last line printed is one JSON object.

Run: .venv/bin/python -m benchmarks.performance.critic_pairs [--states 1760] [--sizes 4 16 32]
"""

from __future__ import annotations

import json

import torch

from benchmarks.common import argument_parser, team_states, timed_features
from mrdiff.critics.team import RBF_WIDTH, SetValueNet, pair_geometry
from mrdiff.numerics import flush_subnormals


def as_products(net: SetValueNet, position, velocity, present) -> torch.Tensor:
    """The same [..., M, 32] features as net._neighbourhood, summed as products over j."""
    distance, direction, relative = pair_geometry(position, velocity)
    closing = -(relative * direction).sum(-1)
    m = present.shape[-1]
    others = present[..., None, :] * (1 - torch.eye(m, dtype=present.dtype))
    scaled = (distance[..., None] - net.centres) / RBF_WIDTH
    basis = torch.exp(-scaled * scaled) * others[..., None]  # [..., i, j, K]
    terms = (
        basis,
        basis * direction[..., :1],
        basis * direction[..., 1:],
        basis * closing[..., None],
    )
    return torch.stack([t.sum(-2) for t in terms], dim=-2).flatten(-2)


def main() -> None:
    parser = argument_parser(__doc__)
    parser.add_argument("--states", type=int, default=1760, help="team states (10 plans x 176)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[4, 16, 32])
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    flush_subnormals()
    torch.set_num_threads(2)
    torch.manual_seed(0)
    net, rows = SetValueNet(), []
    for n in args.sizes:
        inputs = (*team_states(args.states, n), args.rounds)
        einsum_s, (f0, g0) = timed_features(net._neighbourhood, *inputs)
        products_s, (f1, g1) = timed_features(lambda p, v, m: as_products(net, p, v, m), *inputs)
        row = {
            "n": n,
            "einsum_s": einsum_s,
            "products_s": products_s,
            "ratio": einsum_s / products_s,
            "feature_diff": float((f0 - f1).abs().max()),
            "gradient_diff": float(max((a - b).abs().max() for a, b in zip(g0, g1, strict=True))),
        }
        rows.append(row)
        print(
            f"{n:>3} robots: einsum {1000 * einsum_s:.1f} ms, products {1000 * products_s:.1f} "
            f"ms ({row['ratio']:.2f}x); largest difference {row['feature_diff']:.1e} in the "
            f"features, {row['gradient_diff']:.1e} in the gradient",
            flush=True,
        )
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
