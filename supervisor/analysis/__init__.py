"""Analysis tools: positive rotation property and stability map (§3.3-3.4), circle criterion (§4.3)."""
