"""Warp kernels that lay out the per-world course boxes.

The course frame of a world has +x along the run, +y to the left and +z up, with the
course top surface at z = 0. Boxes are axis aligned in that frame. A world's course frame
is placed in the simulation by a per-world transform (identity unless the worlds were
replicated with spacing or transforms).
"""

import warp as wp

ROLE_BEFORE = wp.constant(0)
"""Ground box before the gap: spans x in [run-out start, gap start]."""
ROLE_AFTER = wp.constant(1)
"""Ground box after the gap: spans x in [gap start + gap size, run-out end]."""
ROLE_HURDLE = wp.constant(2)
"""Hurdle wall centred in the gap, its top at the hurdle height."""


@wp.kernel
def course_world_frames(
    shape_transform: wp.array[wp.transform],
    course_shape: wp.array2d[wp.int32],
    box_center: wp.array[wp.vec3],
    # outputs
    world_frame: wp.array[wp.transform],
):
    """Recover each world's course frame from the pose of its first course box.

    Launch with ``dim = num_envs``.

    Args:
        shape_transform: Model shape transforms; course boxes are static, so these are
            world-frame poses [m, unitless quaternion], shape [shape_count].
        course_shape: Global shape index of each world's course boxes, shape
            [num_envs, box_count].
        box_center: Centre of each box in the course frame as built [m], shape [box_count].
        world_frame: Output pose of each world's course frame [m, unitless quaternion],
            shape [num_envs].
    """
    w = wp.tid()
    built = shape_transform[course_shape[w, 0]]
    world_frame[w] = wp.transform_multiply(
        built, wp.transform_inverse(wp.transform(box_center[0], wp.quat_identity()))
    )


@wp.kernel
def layout_course(
    env_mask: wp.array[wp.bool],
    new_gap_start: wp.array[float],
    new_gap_size: wp.array[float],
    new_hurdle_height: wp.array[float],
    course_shape: wp.array2d[wp.int32],
    box_role: wp.array[wp.int32],
    box_center: wp.array[wp.vec3],
    box_half: wp.array[wp.vec3],
    world_frame: wp.array[wp.transform],
    # outputs
    gap_start: wp.array[float],
    gap_size: wp.array[float],
    hurdle_height: wp.array[float],
    shape_transform: wp.array[wp.transform],
    shape_scale: wp.array[wp.vec3],
    shape_collision_radius: wp.array[float],
    shape_collision_aabb_lower: wp.array[wp.vec3],
    shape_collision_aabb_upper: wp.array[wp.vec3],
):
    """Move and resize the course boxes of the masked worlds.

    Launch with ``dim = (num_envs, box_count)``. A box keeps the y and z extents it
    was built with, except the hurdle, whose top follows the hurdle height; its x extent
    follows the gap (see ``ROLE_*``). Worlds whose mask entry is ``False`` are left as
    they are.

    Args:
        env_mask: Which worlds to change, shape [num_envs].
        new_gap_start: Gap start x in the course frame [m], shape [num_envs].
        new_gap_size: Gap length along x [m], shape [num_envs].
        new_hurdle_height: Hurdle top height above the course surface [m], shape
            [num_envs]; read only for hurdle boxes.
        course_shape: Global shape index of each world's course boxes, shape
            [num_envs, box_count].
        box_role: ``ROLE_*`` of each box, shape [box_count].
        box_center: Centre of each box in the course frame as built [m], shape [box_count].
        box_half: Half extents of each box as built [m], shape [box_count].
        world_frame: Pose of each world's course frame [m, unitless quaternion], shape [num_envs].
        gap_start: Per-world gap start [m], updated for masked worlds, shape [num_envs].
        gap_size: Per-world gap size [m], updated for masked worlds, shape [num_envs].
        hurdle_height: Per-world hurdle height [m], updated for masked worlds, shape [num_envs].
        shape_transform: Model shape transforms [m, unitless quaternion], shape [shape_count].
        shape_scale: Model shape scales (box half extents) [m], shape [shape_count].
        shape_collision_radius: Model broad-phase bounding radii [m], shape [shape_count].
        shape_collision_aabb_lower: Model local collision AABB lower corners [m], shape [shape_count].
        shape_collision_aabb_upper: Model local collision AABB upper corners [m], shape [shape_count].
    """
    w, k = wp.tid()
    if not env_mask[w]:
        return

    g_x = new_gap_start[w]
    g_s = new_gap_size[w]
    h = new_hurdle_height[w]
    if k == 0:
        gap_start[w] = g_x
        gap_size[w] = g_s
        hurdle_height[w] = h

    c = box_center[k]
    half = box_half[k]
    role = box_role[k]
    if role == ROLE_BEFORE:
        start_x = c[0] - half[0]
        c = wp.vec3(0.5 * (start_x + g_x), c[1], c[2])
        half = wp.vec3(0.5 * (g_x - start_x), half[1], half[2])
    elif role == ROLE_AFTER:
        end_x = c[0] + half[0]
        c = wp.vec3(0.5 * (g_x + g_s + end_x), c[1], c[2])
        half = wp.vec3(0.5 * (end_x - g_x - g_s), half[1], half[2])
    elif role == ROLE_HURDLE:
        bottom_z = c[2] - half[2]
        c = wp.vec3(g_x + 0.5 * g_s, c[1], 0.5 * (bottom_z + h))
        half = wp.vec3(half[0], half[1], 0.5 * (h - bottom_z))

    s = course_shape[w, k]
    shape_transform[s] = wp.transform_multiply(world_frame[w], wp.transform(c, wp.quat_identity()))
    shape_scale[s] = half
    shape_collision_radius[s] = wp.length(half)
    shape_collision_aabb_lower[s] = -half
    shape_collision_aabb_upper[s] = half
