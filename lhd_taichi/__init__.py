"""lhd_taichi: the coupled loader world, sensors, environments and the `lhd` command line."""
