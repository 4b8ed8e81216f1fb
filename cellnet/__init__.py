"""The network between cells: messages, framing, serial links, topology, broadcast, faults."""
