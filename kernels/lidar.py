"""Warp kernels of the batched LiDAR: per-env rays cast against that env's course boxes."""

import warp as wp

_PARALLEL_EPS = wp.constant(1.0e-12)
_FAR = wp.constant(1.0e30)
FRAME_ROTATED = wp.constant(0)
"""An env whose boxes are not all aligned with the world's axes: each ray is turned into each box's frame."""
FRAME_ALIGNED = wp.constant(1)
"""An env whose boxes all have the world's axes."""
FRAME_ALIGNED_BELOW = wp.constant(2)
"""An env whose boxes all have the world's axes and lie below its sensor: a ray that does not point
down hits none of them."""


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


@wp.func
def ray_aligned_box_distance(
    origin: wp.vec3, direction: wp.vec3, inv_direction: wp.vec3, half_extents: wp.vec3
) -> float:
    """:func:`ray_box_distance` with the direction's reciprocals given (a box with the ray's axes).

    The same operations on the same values as :func:`ray_box_distance`, but for ``1 / direction``
    taken from ``inv_direction`` (read only on the axes the ray is not parallel to), so that the
    boxes of one frame share the divisions: the same distance, to the bit.
    """
    t_near = float(-_FAR)
    t_far = float(_FAR)
    for i in range(3):
        if wp.abs(direction[i]) < _PARALLEL_EPS:
            if wp.abs(origin[i]) > half_extents[i]:
                return -1.0
        else:
            t1 = (-half_extents[i] - origin[i]) * inv_direction[i]
            t2 = (half_extents[i] - origin[i]) * inv_direction[i]
            t_near = wp.max(t_near, wp.min(t1, t2))
            t_far = wp.min(t_far, wp.max(t1, t2))
    if t_far < wp.max(t_near, 0.0):
        return -1.0
    return wp.max(t_near, 0.0)


@wp.kernel
def lidar_frames(
    body_q: wp.array[wp.transform],
    sensor_body: wp.array[wp.int32],
    mount: wp.transform,
    course_shape: wp.array2d[wp.int32],
    shape_transform: wp.array[wp.transform],
    shape_scale: wp.array[wp.vec3],
    env_mask: wp.array[wp.bool],
    # outputs
    sensor_rotation: wp.array[wp.quat],
    box_rotation: wp.array2d[wp.quat],
    box_origin: wp.array2d[wp.vec3],
    aligned: wp.array[wp.int32],
):
    """What every ray of an env's scan shares: the sensor's pose, and the boxes' frames seen from it.

    Launch with ``dim = num_envs``, before :func:`lidar_scan`.

    Args:
        body_q: Body poses in the world frame [m, unitless quaternion], shape [body_count].
        sensor_body: Global index of the body carrying each env's sensor, shape [num_envs].
        mount: Sensor pose in that body's frame [m, unitless quaternion].
        course_shape: Global shape index of each env's course boxes, shape [num_envs, box_count].
        shape_transform: Model shape transforms [m, unitless quaternion], shape [shape_count].
        shape_scale: Model shape scales (box half extents) [m], shape [shape_count].
        env_mask: Which envs to scan, shape [num_envs]; the others are left as they are.
        sensor_rotation: Output orientation of each env's sensor in the world frame, shape [num_envs].
        box_rotation: Output inverse orientation of each box, shape [num_envs, box_count].
        box_origin: Output sensor position in each box's frame [m], shape [num_envs, box_count].
        aligned: Output frame of each env's boxes: :data:`FRAME_ALIGNED` where every box has the
            world's axes (the identity orientation, as the course's boxes are built),
            :data:`FRAME_ALIGNED_BELOW` where they also lie below the sensor (its height over each
            box's centre above the box's half height), else :data:`FRAME_ROTATED`; shape [num_envs].
    """
    e = wp.tid()
    if not env_mask[e]:
        return
    sensor = wp.transform_multiply(body_q[sensor_body[e]], mount)
    origin = wp.transform_get_translation(sensor)
    sensor_rotation[e] = wp.transform_get_rotation(sensor)
    axes = wp.int32(1)
    below = wp.int32(1)
    for k in range(course_shape.shape[1]):
        s = course_shape[e, k]
        box = shape_transform[s]
        rotation = wp.transform_get_rotation(box)
        q_inv = wp.quat_inverse(rotation)
        box_rotation[e, k] = q_inv
        local_origin = wp.quat_rotate(q_inv, origin - wp.transform_get_translation(box))
        box_origin[e, k] = local_origin
        if rotation[0] != 0.0 or rotation[1] != 0.0 or rotation[2] != 0.0 or rotation[3] != 1.0:
            axes = 0
        if not (local_origin[2] > shape_scale[s][2]):
            below = 0
    frame = FRAME_ROTATED
    if axes != 0:
        frame = FRAME_ALIGNED
        if below != 0:
            frame = FRAME_ALIGNED_BELOW
    aligned[e] = frame


@wp.kernel
def lidar_scan(
    sensor_rotation: wp.array[wp.quat],
    box_rotation: wp.array2d[wp.quat],
    box_origin: wp.array2d[wp.vec3],
    aligned: wp.array[wp.int32],
    ray_direction: wp.array[wp.vec3],
    course_shape: wp.array2d[wp.int32],
    shape_scale: wp.array[wp.vec3],
    max_range: float,
    env_mask: wp.array[wp.bool],
    # outputs
    depth: wp.array2d[float],
):
    """Normalised depth of each env's LiDAR rays against that env's course boxes.

    Launch with ``dim = (num_envs, ray_count)`` after :func:`lidar_frames`. Only the boxes listed
    for an env are tested, so other envs' geometry and the robot's own bodies are never seen. A
    ray is turned into each box's frame (its direction by the box's inverse orientation), unless
    every box of the env has the world's axes: there a box's frame turns nothing (a rotation by
    the identity gives its vector back, to the bit, but for a zero's sign, which no test of the
    slab method reads), and the boxes share the ray's direction and its reciprocals. Where the
    boxes also lie below the sensor, a ray that does not point down misses them all, as the slab
    method finds (on the z axis both distances come out negative, or the ray runs parallel above
    the box), and reads 1 without the tests.

    Args:
        sensor_rotation: Each env's sensor orientation in the world frame, shape [num_envs].
        box_rotation: Each box's inverse orientation, shape [num_envs, box_count].
        box_origin: The sensor's position in each box's frame [m], shape [num_envs, box_count].
        aligned: The frame of each env's boxes (:func:`lidar_frames`), shape [num_envs].
        ray_direction: Unit ray directions in the sensor frame, shape [ray_count].
        course_shape: Global shape index of each env's course boxes (static boxes, so
            their shape transforms are world-frame poses), shape [num_envs, box_count].
        shape_scale: Model shape scales (box half extents) [m], shape [shape_count].
        max_range: Range that reads 1 [m]; misses also read 1.
        env_mask: Which envs to scan, shape [num_envs]; the others keep their depths.
        depth: Output hit distance divided by ``max_range``, clipped to [0, 1], shape
            [num_envs, ray_count].
    """
    e, r = wp.tid()
    if not env_mask[e]:
        return
    direction = wp.quat_rotate(sensor_rotation[e], ray_direction[r])
    nearest = float(max_range)
    frame = aligned[e]
    if frame == FRAME_ROTATED:
        for k in range(course_shape.shape[1]):
            local_direction = wp.quat_rotate(box_rotation[e, k], direction)
            t = ray_box_distance(box_origin[e, k], local_direction, shape_scale[course_shape[e, k]])
            if t >= 0.0 and t < nearest:
                nearest = t
    elif frame == FRAME_ALIGNED or not direction[2] >= 0.0:
        inv_direction = wp.vec3(1.0 / direction[0], 1.0 / direction[1], 1.0 / direction[2])
        for k in range(course_shape.shape[1]):
            half = shape_scale[course_shape[e, k]]
            t = ray_aligned_box_distance(box_origin[e, k], direction, inv_direction, half)
            if t >= 0.0 and t < nearest:
                nearest = t
    depth[e, r] = wp.clamp(nearest / max_range, 0.0, 1.0)
