"""Hardware drivers behind small protocols (`server.drivers.base`): the P3-AT over ARCOS
(`server.drivers.p3at`) and OpenCV cameras (`server.drivers.camera`).

Drivers take the values they need (a URL, limits), never the app's settings: the registry
that builds them from settings is `server.hardware`. The simulator is not a driver:
`server.sim.hardware.SimHardware` runs the simulated P3-AT behind the same `P3atRobot`.
"""
