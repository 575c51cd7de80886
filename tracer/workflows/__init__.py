"""Workflows over renders: parameter sweeps, the accuracy-vs-time study, and
Mitsuba 3 as the reference."""
