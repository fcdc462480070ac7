"""Pioneer P3-AT over ARCOS: `protocol` (sans-I/O codec), `transport` (pyserial), `driver`."""
