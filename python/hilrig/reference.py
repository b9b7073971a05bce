"""The paper's reference as the rig computes it: waypoints joined by quintic (minimum-jerk)
segments, s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, held before the first and after the last (the Rust
``hil_reference``, operation for operation, so that a controller tracking it in Python
sees the same numbers)."""

import bisect
from dataclasses import dataclass

PAPER = [
    (0.0, (0.0, 0.0, 0.0), 0.0),
    (10.0, (0.5, 1.0, 1.0), 0.0),
    (20.0, (0.0, 0.0, 1.0), 0.0),
]


@dataclass
class Sample:
    p: tuple
    v: tuple
    psi: float
    dpsi: float


class Quintic:
    def __init__(self, waypoints=PAPER):
        self.points = list(waypoints)
        self.times = [w[0] for w in self.points]

    def sample(self, t: float) -> Sample:
        nxt = bisect.bisect_right(self.times, t)
        if nxt == 0:
            return self._hold(self.points[0])
        if nxt == len(self.points):
            return self._hold(self.points[-1])
        (t0, p0, psi0), (t1, p1, psi1) = self.points[nxt - 1], self.points[nxt]
        dur = t1 - t0
        tau = (t - t0) / dur
        t2, t3 = tau * tau, tau * tau * tau
        s = t3 * (10.0 - 15.0 * tau + 6.0 * t2)
        ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2) / dur
        p = tuple(p0[i] + (p1[i] - p0[i]) * s for i in range(3))
        v = tuple((p1[i] - p0[i]) * ds for i in range(3))
        dpsi = psi1 - psi0
        return Sample(p, v, psi0 + dpsi * s, dpsi * ds)

    @staticmethod
    def _hold(w) -> Sample:
        return Sample(tuple(w[1]), (0.0, 0.0, 0.0), w[2], 0.0)


def paper() -> Quintic:
    return Quintic(PAPER)
