"""All SQL lives here; services call these functions and hold the rules."""
