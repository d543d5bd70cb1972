"""The engine's test flights over the inner grid (spacing 60 m, 3 rings, 30 m high): a
random-waypoint path, a lawnmower survey and a straight line, as make_trajectory options."""

PATHS = {
    "random_waypoint": dict(
        rate=10.0, duration=20.0, area=[-90.0, 90.0, -90.0, 90.0], speed_range=[5.0, 15.0]
    ),
    "lawnmower": dict(
        rate=5.0,
        duration=60.0,
        rectangle=[-90.0, 90.0, -60.0, 60.0],
        lane_spacing=30.0,
        speed=10.0,
    ),
    "line": dict(rate=10.0, duration=20.0, start=[-100.0, 0.0], heading=0.0, speed=10.0),
}
