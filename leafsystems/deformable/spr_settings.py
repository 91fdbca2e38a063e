"""The SPR settings of the rope skills (observer, task planner, T-SPR transfer), every field that changes a result
given explicitly, so that a change of :class:`leafsystems.registration.params.SprParams`' defaults cannot move them
(why translation is off: ``docs/notes/deformable.md``)."""

from leafsystems.registration.params import SprParams

__all__ = ["rope_spr_params"]


_PINNED_SPR = dict(beta=2.0, lam=3.0, tau=100.0, k=5, w=0.1, normalize=True, frame="own", estimate_w=False,
                   robust_normalize=True, gamma=10.0, debias=False, translation=False, converge="q",
                   tol=1e-6)



def rope_spr_params(**overrides) -> SprParams:
    """SprParams with the pinned fields above, updated by ``overrides``."""
    return SprParams(**{**_PINNED_SPR, **overrides})
