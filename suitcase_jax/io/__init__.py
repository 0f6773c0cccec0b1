"""Result files: sweep outputs as HDF5 that is also valid netCDF-4 (`hdf5`)."""

from __future__ import annotations
