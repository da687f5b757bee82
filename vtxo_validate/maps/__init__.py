"""The validity map: where each model holds, a campaign of cases over a grid
of orbits and separations, run through the API (:mod:`vtxo_validate.api`)."""
