"""The run: the master (master.py), value transfers, observers, the coupling estimate, checkpoints,
the Python loop (python_loop.py, the readable reference) and the compiled one (native_loop.py over
native/). Nothing is imported here."""
