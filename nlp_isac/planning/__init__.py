"""Layer 5: initial trajectories (the raster DP) and the threshold checks run before any
solve (`initial`); above the steps, whose most robust design checks the DP path on error
disks."""
