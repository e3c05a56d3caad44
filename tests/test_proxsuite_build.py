"""ProxSuite runs its baseline build, whose answers do not depend on where the heap puts its arrays."""

from __future__ import annotations

import numpy as np

import rrc_opt  # noqa: F401  (chooses the build)
from rrc_opt import _proxsuite


def test_rrc_opt_loads_the_baseline_build():
    import proxsuite

    assert _proxsuite.build_name(proxsuite) == _proxsuite.BASELINE
    assert hasattr(proxsuite.instructionset, "has_AVX2")  # the real module, not the stand-in


def _shifted(x: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A copy of ``x`` starting at a random 8-byte offset inside a fresh buffer."""
    buf = np.empty(x.size + 8)
    k = int(rng.integers(0, 8))
    out = buf[k:k + x.size].reshape(x.shape)
    out[...] = x
    return out


def test_the_same_qp_gives_the_same_bits_wherever_its_arrays_lie():
    """30 random dense QPs, each solved 24 times from copies at random offsets with other allocations between:
    one answer per problem, to the bit (ProxSuite's AVX builds gave two or more for about half of them)."""
    from proxsuite import proxqp

    keep = []
    for seed in range(30):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(3, 20))
        neq, nin = int(rng.integers(0, n)), int(rng.integers(0, 2 * n))
        M = rng.normal(size=(n, n))
        H = M @ M.T + np.eye(n) * (seed % 3 == 0)
        data = [H, rng.normal(size=n), rng.normal(size=(neq, n)), rng.normal(size=neq), rng.normal(size=(nin, n)),
                -0.5 * np.ones(nin), np.ones(nin)]
        answers = set()
        for _ in range(24):
            keep.append(np.empty(int(rng.integers(1, 50))))  # move the heap on
            qp = proxqp.dense.QP(n, neq, nin)
            qp.init(*(_shifted(x, rng) for x in data))
            qp.solve()
            answers.add(qp.results.x.tobytes())
        assert len(answers) == 1, f"problem {seed}: {len(answers)} different answers"
