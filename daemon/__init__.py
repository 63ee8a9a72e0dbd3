"""gaitsync: real-time controller daemon for powered lower-limb orthoses."""

__version__ = "0.1.0"
