"""The results of a run: atomic file IO (atomic.py), the in-memory recorder (recorder.py), the
stream to signals.npy (stream.py) and the `results` command (cli.py, ``python -m cosim.results``).
Nothing is imported here."""
