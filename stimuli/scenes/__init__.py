"""Scene content of Section 6: objects, environment maps and their directional lights."""
