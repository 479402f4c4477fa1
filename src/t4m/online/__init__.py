"""Mapping on a robot: a per-frame online mapper over a trained model."""

from t4m.online.mapper import WINDOW, OnlineMap, OnlineMapper

__all__ = ["WINDOW", "OnlineMap", "OnlineMapper"]
