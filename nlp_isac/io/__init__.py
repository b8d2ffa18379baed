"""Layer 7: files. `h5`: the HDF5 plumbing every format shares (atomic writes, validated
opening, reading helpers); `results_file`: the results format (designs of one scenario);
`lock`: the lock of a file rewritten many times; `provenance`: the versions and git commit
every output records. The sweep's format lives with its data model in `nlp_isac.study`."""
