"""Golden trace digests: the behaviour lock (see cases.py)."""
