"""Data in and out of the route store (issue 20), one module per job.

- `trajectory`: a recorded run as per-step rows (time, route distance, estimate, odometry,
  command, ICC peak, the simulator's truth and lateral error), JSON or CSV;
- `mcap_export`: a run or a route as an MCAP file with Foxglove's well-known schemas;
- `bag_import`: a recorded drive (ROS 1 / ROS 2 bag, MCAP) as a new taught route;
- `service`: `DataExchange`, the part the `Runtime` exposes to the API and the commands.
"""
