"""Data files shipped with t4m (SMNet reference splits and whole-floor map geometry)."""
