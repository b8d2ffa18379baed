"""Layer 7: files. `storage`: HDF5 results and sweep files, atomic writes, validated reads,
the sweep's plain data model (`SweepConfig`, `SweepData`, `InstanceResult`) and its lock;
`provenance`: the versions and git commit every output records."""
