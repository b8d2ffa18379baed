"""Layer 1, the bottom: the scenario, the errors, one result type and the options.

Imports nothing else of the package. `scenario` (frozen `Scenario`, SI units, TOML),
`errors` (`ScenarioError`, `ResultsFileError`, `OutputWriteError`), `result` (`Result`,
`Status`), `options` (one frozen dataclass per step and method), `propulsion` (the
propulsion power and the least flight energy, which a `Scenario` checks its budget against),
`constants` (the values several layers share, named by role).
"""
