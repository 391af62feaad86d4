"""Files and checks: typed YAML, result files, output folders, validation, work limits."""
