"""ltrrie: build LTRRIE-FC-style datasets (open-vocabulary carry instructions over household images)."""
__version__ = "0.1.0"
