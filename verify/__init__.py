"""verify/: certified bounds over operating boxes (interval branch and bound)."""
