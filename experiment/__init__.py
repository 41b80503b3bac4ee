"""The psychophysical experiment of Section 6: observers, trials, session files."""
