"""The options of a training run (options.py, in groups), how a run's are resolved from the user's
values (resolve.py), named configurations (presets.py), retired study options (retired.py), the
seven methods (methods.py) and where the networks run (hardware.py)."""
