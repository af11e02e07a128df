"""Seeding, devices, run folders, checkpoints and metric logs."""
