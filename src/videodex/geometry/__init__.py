"""videodex.geometry: pure math of the wrist chain (no I/O, no other videodex stages).

so3, se3      rotations (rotation vectors, quaternions, fixed-axis rpy, unwrapping), poses
intrinsics    pinhole cameras, the paper's GoPro calibration scaled to a resolution
frames        accelerometer / camera / levelled / world frames, pitch-roll <-> rotation
gravity       GravityMethod (surface, imu, vanishing, fixed, random), from_accelerometer
surface       RANSAC floor plane from depth;  vanishing: vertical vanishing point (LSD)
pnp           wrist in camera: solvePnPRansac + LM, per-frame errors, failures flagged
odometry      monocular visual odometry (+ odometry_map, bundle: local BA, ATE)
workspace     world to robot: workspace fit, the paper's augmentation
signal        zero-phase low-pass, RBF resampling to 200 steps
"""
