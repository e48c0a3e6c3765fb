"""`hexapod bench`: the stack's performance figures, measured side by side in one run.

Each area has a module here with `figures(quick: bool) -> dict[str, float]`; `AREAS` lists
them in the order they run. A figure's target is in `TARGETS`.
"""

AREAS = (
    "services.bench.gait_bench",       # gait_tick_us, ik_batch_legs_per_s
    "services.bench.bus_bench",        # bus_hop_us_p99
    "services.bench.servo_bench",      # maestro_frame_encode_us, serial_link_use_*, joints_to_serial_ms_p99
    "services.bench.vision_bench",     # vision_frame_ms, vision_speedup_vs_naive
    "services.bench.dynamics_bench",   # dynamics_check_tick_us
    "services.bench.loop_bench",       # frame_to_serial_ms_p99, sim_realtime_factor
    "services.bench.record_bench",     # record_write_msgs_per_s, record_write_mb_per_s, record_frames_mb_per_s
)

# name -> (comparison, target)
TARGETS = {
    "gait_tick_us": ("<=", 100.0),
    "ik_batch_legs_per_s": (">=", 5e6),
    "vision_frame_ms": ("<=", 2.0),
    "vision_speedup_vs_naive": (">=", 4.0),
    "bus_hop_us_p99": ("<=", 500.0),
    "frame_to_serial_ms_p99": ("<=", 10.0),
    "serial_link_use": (">=", 0.95),
    "serial_link_use_9600": (">=", 0.95),
    "serial_link_use_115200": (">=", 0.95),
    "sim_realtime_factor": (">=", 2.0),
}
