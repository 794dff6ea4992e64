"""Files: networks in HDF5 (schema, provenance, bit-exact, validated on load), atomic writes,
the authors' BinV2 and LAMMPS data (`formats`), any of them by extension (`read_any`,
`write_any`). Everything is re-exported here.
"""

from .hdf5 import (  # noqa: F401
    SCHEMA, NetworkFileError, atomic_path, provenance, spec_dict, write_network_group,
    read_network_group, save_network, load_network, PROPAGATOR_SCHEMA,
    propagator_settings_dict, write_propagator)
from .formats import (  # noqa: F401
    read_binv2, write_binv2, write_lammps_data, read_any, write_any)
from .formats import _BOND, _HEADER, _NODE  # noqa: F401 (the BinV2 record layouts)
from .hdf5 import _FIELDS  # noqa: F401

NetworkFileError.__module__ = __name__  # raised as dnet_jax.io.NetworkFileError
