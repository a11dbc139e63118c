"""Closed-curve geometry: arc length, projection and loaders for every curve kind."""
