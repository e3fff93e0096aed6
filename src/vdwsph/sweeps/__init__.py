"""Bundled sweeps, runnable by name: ``sph-sweep phase_diagram``."""
