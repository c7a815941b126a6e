"""Systems as data: the scenario model, the scenario files (TOML) and their reader."""
