"""Files: networks in HDF5 (schema, provenance, bit-exact, validated on load), atomic writes,
the authors' BinV2 and LAMMPS data (`formats`), any of them by extension (`read_any`,
`write_any`). Everything is re-exported here, loaded on first use (`dnet_jax._lazy`): `files`
needs numpy and h5py alone, `hdf5` and `formats` JAX.
"""

from .._lazy import attach as _attach
from .files import NetworkFileError

NetworkFileError.__module__ = __name__  # raised as dnet_jax.io.NetworkFileError

__getattr__, __dir__, __all__ = _attach(__name__, {
    **{name: ".files:" + name for name in (
        "SCHEMA", "atomic_path", "provenance", "spec_dict", "read_arrays", "load_arrays",
        "_FIELDS")},
    **{name: ".hdf5:" + name for name in (
        "write_network_group", "read_network_group", "save_network", "load_network",
        "PROPAGATOR_SCHEMA", "propagator_settings_dict", "write_propagator")},
    **{name: ".formats:" + name for name in (
        "read_binv2", "write_binv2", "write_lammps_data", "read_any", "write_any", "_BOND",
        "_HEADER", "_NODE")},  # _BOND, _HEADER, _NODE: the BinV2 record layouts
}, __path__)
__all__ = [*__all__, "NetworkFileError"]
