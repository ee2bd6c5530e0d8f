"""dodge: narrow, well-timed dodges for fighting-game characters."""
__version__ = "0.1.0"
