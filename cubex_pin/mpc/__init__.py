"""MPC solver core (placeholder, filled in below)."""
