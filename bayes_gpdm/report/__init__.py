"""Figures and reports (thin, impure shells over the numerical core)."""
