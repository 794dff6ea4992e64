"""dnet_jax: differentiable energy minimisation of 2D double-network spring models.

The data flow is one way: ``generate -> Network -> minimise / response / scenes -> records ->
analysis -> numbers and plots`` (docs/layout.md shows the layers). Precision is chosen by the
entry point (``jax.config.update("jax_enable_x64", True)`` for the float64 default); importing
this package changes no global configuration.
"""

__version__ = "0.3.0"

from ._lazy import attach as _attach

__getattr__, __dir__, __all__ = _attach(__name__, {  # and every subpackage and module
    "damage": ".analysis.damage", "surrogate": ".design.surrogate",
    "tangent": ".linalg.tangent", "fire": ".minimise.fire", "newton": ".minimise.newton",
    "relax": ".minimise.fire",  # the module's name before the layers
    "run": ".records.run", "runfile": ".records.runfile",
    "bond_removal": ".response.bond_removal", "implicit": ".response.implicit",
    "propagator": ".response.propagator",
    "NetworkSpec": ".generate:NetworkSpec", "UNIAXIAL": ".loading:UNIAXIAL",
    "UniaxialStretch": ".loading:UniaxialStretch", "FireSettings": ".minimise:FireSettings",
    "NewtonSettings": ".minimise:NewtonSettings", "RelaxResult": ".minimise:RelaxResult",
    "MATRIX": ".network:MATRIX", "SACRIFICIAL": ".network:SACRIFICIAL",
    "Network": ".network:Network", "CGSettings": ".response.linear:CGSettings",
    "Moduli": ".response.linear:Moduli", "StretchProtocol": ".scenes:StretchProtocol",
    "preset": ".scenes:preset"}, __path__)
__all__ = [*__all__, "__version__"]
