"""The one strict base of every parameter set and config (sim, learn, experiments): typed,
frozen, unknown keys rejected. The experiment configs embed these models directly, so a YAML
key maps onto one field here.
"""

from pydantic import BaseModel, ConfigDict


class Params(BaseModel):
    """Frozen pydantic model that rejects unknown keys and non-finite numbers."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
