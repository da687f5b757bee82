"""vtxo-validate: validation harness for the VTXO linearized relative-motion model.

The model under test is the VTXO paper's eqs. 1-4 (``vtxo_validate.linear``);
the independent truth lives in the ``truth`` package.
"""

__version__ = "0.1.0"
