"""Base class for learner parameter sets: typed, frozen, unknown keys rejected.

The same config as :class:`sim.params.Params` (the one base of ``sim`` and ``experiments``),
kept here because ``learn`` and ``sim`` do not import each other and the project installs no
package both could import (``tests/test_layers.py`` checks the two say the same). The
experiment configs embed these models directly, so a YAML key maps onto one field here.
"""

from pydantic import BaseModel, ConfigDict


class Params(BaseModel):
    """Frozen pydantic model that rejects unknown keys and non-finite numbers."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
