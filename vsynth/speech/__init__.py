"""Speech front end (filled in below)."""
