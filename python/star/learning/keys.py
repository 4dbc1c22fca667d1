"""ActorKey: which actor of a pool a training job makes.

Sector i's own actor is ActorKey(i); a sector straight behind the base may also have
an inner actor for its near targets (star.learning.arm_family.inner_band),
ActorKey(i, inner=True). The weight pool on disk and its selector address the same
actors by one integer, i or P + i (star.pool.WeightPool); `pool_key` and `from_pool_key`
are the only place the training code converts between the two.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import total_ordering


@total_ordering
@dataclass(frozen=True)
class ActorKey:
    """One actor of a pool of P sectors: sector `partition`'s own, or its inner one.

    Keys sort as the pool lists its actors: every sector's own actor, then the inner
    ones (so a serial run trains them in the order it always has)."""

    partition: int
    inner: bool = False

    def __lt__(self, other: object) -> bool:
        if not isinstance(other, ActorKey):
            return NotImplemented
        return (self.inner, self.partition) < (other.inner, other.partition)

    def __str__(self) -> str:
        if self.inner:
            return f"partition {self.partition}'s inner actor"
        return f"partition {self.partition}"

    def pool_key(self, P: int) -> int:
        """The integer the weight pool addresses this actor by: i, or P + i if inner."""
        if not 0 <= self.partition < P:
            raise ValueError(f"partition {self.partition} is not in [0, {P})")
        return self.partition + (P if self.inner else 0)

    @classmethod
    def from_pool_key(cls, key: int, P: int) -> ActorKey:
        """The actor the weight pool's integer key names (i, or P + i: i's inner actor)."""
        if not 0 <= key < 2 * P:
            raise ValueError(f"actor key must be in [0, {2 * P}), got {key}")
        return cls(key % P, inner=key >= P)


__all__ = ["ActorKey"]
