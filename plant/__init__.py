"""Physics of objects riding on a discrete actuator array (paper §2). numpy only, no trio."""
