"""The system description: system files (system.py), the integer-tick schedule (schedule.py) and the
extrapolation tables (extrapolation.py). It reads model descriptions through cosim.fmi.description
only, never a ctypes wrapper. Nothing is imported here."""
