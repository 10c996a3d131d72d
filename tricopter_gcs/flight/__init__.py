"""Scripted flight tests through MAVSDK (scripted hover tests; to come)."""
