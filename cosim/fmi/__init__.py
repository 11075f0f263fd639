"""The FMU bindings, the lowest layer: base.py (status, FmuError, the Instance interface),
description.py (model descriptions, ctypes-free), fmi2.py, fmi3.py, fmi3_scheduled.py,
isolation.py, model_exchange.py (Model Exchange integrated by cvode.py's CVODE) and loading.py
(the instances of a system) on top. Nothing is imported here."""
