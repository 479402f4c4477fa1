"""Tests of t4m.geometry."""
