"""dnet_jax: differentiable energy minimisation of 2D double-network spring models."""
__version__ = "0.1.0"
