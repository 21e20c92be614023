"""Checks of a design and its C: Unity tests, PIL on QEMU, SIL over CAN, populations, sweeps.

``unity`` builds and runs a generated controller's Unity tests, ``pil`` runs it on emulated
Cortex-M4F and M0, ``sil/`` runs it as a CAN node against the Python plant, ``population``
verifies a design on a plant population, and ``sweep`` runs parameter grids times populations
on Dask.
"""
