"""dnet_jax: differentiable energy minimisation of 2D double-network spring models.

The data flow is one way: ``generate -> Network -> relax / response -> numbers and plots``.
Precision is chosen by the entry point (``jax.config.update("jax_enable_x64", True)`` for the
float64 default); importing this package changes no global configuration.
"""

__version__ = "0.1.0"

from . import analysis, breaking, energy, generate, io, network, plot, relax, response  # noqa: E402
from . import bond_removal, design, implicit, newton, run, runfile, scenes, surrogate, tangent  # noqa: E402
from . import damage, toy  # noqa: E402
from .generate import NetworkSpec  # noqa: E402
from .network import MATRIX, SACRIFICIAL, Network  # noqa: E402
from .newton import NewtonSettings  # noqa: E402
from .relax import FireSettings, RelaxResult  # noqa: E402
from .response import CGSettings, Moduli  # noqa: E402

__all__ = ["analysis", "bond_removal", "breaking", "design", "implicit", "surrogate", "energy",
           "generate", "io", "network", "plot",
           "relax", "response", "run", "runfile", "scenes", "NetworkSpec",
           "Network", "SACRIFICIAL", "MATRIX", "FireSettings", "NewtonSettings", "RelaxResult",
           "CGSettings", "newton", "tangent", "damage", "toy",
           "Moduli", "__version__"]
