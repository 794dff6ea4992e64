"""dnet_jax: differentiable energy minimisation of 2D double-network spring models.

The data flow is one way: ``generate -> Network -> minimise / response / scenes -> records ->
analysis -> numbers and plots`` (docs/layout.md shows the layers). Precision is chosen by the
entry point (``jax.config.update("jax_enable_x64", True)`` for the float64 default); importing
this package changes no global configuration.
"""

__version__ = "0.1.0"

from . import analysis, breaking, design, energy, generate, io, loading, network, plot  # noqa: E402
from . import response, scenes, sweep, toy  # noqa: E402
from .analysis import damage  # noqa: E402
from .design import surrogate  # noqa: E402
from .linalg import tangent  # noqa: E402
from .minimise import fire, newton  # noqa: E402
from .minimise import fire as relax  # noqa: E402  (the module's name before the layers)
from .records import run, runfile  # noqa: E402
from .response import bond_removal, implicit, propagator  # noqa: E402
from .generate import NetworkSpec  # noqa: E402
from .loading import UNIAXIAL, UniaxialStretch  # noqa: E402
from .minimise import FireSettings, NewtonSettings, RelaxResult  # noqa: E402
from .network import MATRIX, SACRIFICIAL, Network  # noqa: E402
from .response.linear import CGSettings, Moduli  # noqa: E402
from .scenes import StretchProtocol, preset  # noqa: E402

__all__ = ["analysis", "bond_removal", "breaking", "damage", "design", "energy", "fire",
           "generate", "implicit", "io", "loading", "network", "newton", "plot", "propagator",
           "relax", "response", "run", "runfile", "scenes", "surrogate", "sweep", "tangent",
           "toy", "CGSettings", "FireSettings", "MATRIX", "Moduli", "Network", "NetworkSpec",
           "NewtonSettings", "RelaxResult", "SACRIFICIAL", "StretchProtocol", "UNIAXIAL",
           "UniaxialStretch", "preset", "__version__"]
