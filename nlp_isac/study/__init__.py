"""Layer 8: studies over many instances: the sweep's data model (`data`) and file format
(`sweep_file`), the Monte Carlo sweep driver (`sweep`), the executors it runs on
(`executors`) and the analysis of a sweep (`analysis`)."""
