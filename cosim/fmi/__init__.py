"""FMU bindings (the layout of issue 20): today the Model Exchange instances and their solver."""
