"""Readers for LiDAR recordings, one module per format."""
