"""Warp kernels of the batched LiDAR: per-env rays cast against that env's course boxes."""

import warp as wp

_PARALLEL_EPS = wp.constant(1.0e-12)
_FAR = wp.constant(1.0e30)


@wp.func
def ray_box_distance(origin: wp.vec3, direction: wp.vec3, half_extents: wp.vec3) -> float:
    """Distance along a ray to a box, by the slab method in the box's local frame.

    Args:
        origin: Ray origin in the box frame [m].
        direction: Unit ray direction in the box frame.
        half_extents: Box half extents [m].

    Returns:
        Distance to the first hit [m]; 0 if the origin is inside the box; -1 on a miss.
    """
    t_near = float(-_FAR)
    t_far = float(_FAR)
    for i in range(3):
        if wp.abs(direction[i]) < _PARALLEL_EPS:
            if wp.abs(origin[i]) > half_extents[i]:
                return -1.0
        else:
            inv_d = 1.0 / direction[i]
            t1 = (-half_extents[i] - origin[i]) * inv_d
            t2 = (half_extents[i] - origin[i]) * inv_d
            t_near = wp.max(t_near, wp.min(t1, t2))
            t_far = wp.min(t_far, wp.max(t1, t2))
    if t_far < wp.max(t_near, 0.0):
        return -1.0
    return wp.max(t_near, 0.0)


@wp.kernel
def lidar_scan(
    body_q: wp.array[wp.transform],
    sensor_body: wp.array[wp.int32],
    mount: wp.transform,
    ray_direction: wp.array[wp.vec3],
    course_shape: wp.array2d[wp.int32],
    shape_transform: wp.array[wp.transform],
    shape_scale: wp.array[wp.vec3],
    max_range: float,
    env_mask: wp.array[wp.bool],
    # outputs
    depth: wp.array2d[float],
):
    """Normalised depth of each env's LiDAR rays against that env's course boxes.

    Launch with ``dim = (num_envs, ray_count)``. Only the boxes listed for an env are
    tested, so other envs' geometry and the robot's own bodies are never seen.

    Args:
        body_q: Body poses in the world frame [m, unitless quaternion], shape [body_count].
        sensor_body: Global index of the body carrying each env's sensor, shape [num_envs].
        mount: Sensor pose in that body's frame [m, unitless quaternion].
        ray_direction: Unit ray directions in the sensor frame, shape [ray_count].
        course_shape: Global shape index of each env's course boxes (static boxes, so
            their shape transforms are world-frame poses), shape [num_envs, box_count].
        shape_transform: Model shape transforms [m, unitless quaternion], shape [shape_count].
        shape_scale: Model shape scales (box half extents) [m], shape [shape_count].
        max_range: Range that reads 1 [m]; misses also read 1.
        env_mask: Which envs to scan, shape [num_envs]; the others keep their depths.
        depth: Output hit distance divided by ``max_range``, clipped to [0, 1], shape
            [num_envs, ray_count].
    """
    e, r = wp.tid()
    if not env_mask[e]:
        return
    sensor = wp.transform_multiply(body_q[sensor_body[e]], mount)
    origin = wp.transform_get_translation(sensor)
    direction = wp.quat_rotate(wp.transform_get_rotation(sensor), ray_direction[r])

    nearest = float(max_range)
    for k in range(course_shape.shape[1]):
        s = course_shape[e, k]
        box = shape_transform[s]
        q_inv = wp.quat_inverse(wp.transform_get_rotation(box))
        local_origin = wp.quat_rotate(q_inv, origin - wp.transform_get_translation(box))
        local_direction = wp.quat_rotate(q_inv, direction)
        t = ray_box_distance(local_origin, local_direction, shape_scale[s])
        if t >= 0.0 and t < nearest:
            nearest = t
    depth[e, r] = wp.clamp(nearest / max_range, 0.0, 1.0)
