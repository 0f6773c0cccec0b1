import os

os.environ.setdefault("MPLBACKEND", "Agg")  # headless plotting in tests
