"""Layer 7: files. `storage`: HDF5 results and sweep files, atomic writes, validated reads,
the sweep's lock."""
