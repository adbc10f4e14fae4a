"""Warp kernels of the LiDAR edge estimate: one scan's bounds on the gap's edges, and the estimate's step.

One thread per env reads its scan's forward and steep rays (their directions already in the level
frame of the trunk's heading) and writes what the scan says (:func:`edge_scan`), then carries the
env's estimate one scan on (:func:`edge_update`): the rules of :mod:`agile_newton.edge_sensing`,
whose torch formulation these kernels reproduce operation by operation, to the bit: the same float32
operations in the same order, minima and maxima that propagate NaN as torch's do, and medians that
are the lower median of the values that are not NaN, as :func:`torch.nanmedian` takes it.
"""

import warp as wp

_FLOAT_MAX = wp.constant(wp.float32(3.4028234663852886e38))
"""The largest finite float32, what ``torch.nan_to_num`` puts for an infinity by default."""


@wp.struct
class EdgeRules:
    """The thresholds of :mod:`agile_newton.edge_sensing` (its constants of the same names)."""

    max_range: float
    drop: float
    min_descent: float
    max_lateral: float
    face_foot: float
    level_agreement: float
    level_share: float
    max_face_step: float
    face_step_tolerance: float
    face_reacquire_steps: int
    face_hold_steps: int


@wp.func
def nan_min(a: float, b: float) -> float:
    """The smaller of ``a`` and ``b``, NaN if either is (``torch.minimum``)."""
    if wp.isnan(a) or wp.isnan(b):
        return wp.nan
    return wp.min(a, b)


@wp.func
def nan_max(a: float, b: float) -> float:
    """The larger of ``a`` and ``b``, NaN if either is (``torch.maximum``)."""
    if wp.isnan(a) or wp.isnan(b):
        return wp.nan
    return wp.max(a, b)


@wp.func
def finite_or(value: float, nan: float, posinf: float, neginf: float) -> float:
    """``value``, or the replacement of a NaN or an infinity (``torch.nan_to_num``)."""
    if wp.isnan(value):
        return nan
    if wp.isinf(value):
        if value > 0.0:
            return posinf
        return neginf
    return value


@wp.func
def lower_median(values: wp.array2d[float], row: int, count: int) -> float:
    """The lower median of ``values[row, :count]`` (none NaN), reordering them; NaN if ``count`` is 0.

    The element of rank ``(count - 1) // 2`` (Hoare's selection), the value :func:`torch.nanmedian`
    gives for the same values.
    """
    if count == 0:
        return wp.nan
    k = (count - 1) // 2
    lo = wp.int32(0)
    hi = count - 1
    while lo < hi:
        pivot = values[row, (lo + hi) // 2]
        i = lo
        j = hi
        while i <= j:
            while values[row, i] < pivot:
                i += 1
            while values[row, j] > pivot:
                j -= 1
            if i <= j:
                swap = values[row, i]
                values[row, i] = values[row, j]
                values[row, j] = swap
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return values[row, k]
    return values[row, k]


@wp.struct
class RayReading:
    """What one edge ray of a scan reads, in the level frame (:func:`read_ray`)."""

    hit: wp.bool
    hit_ahead: float
    hit_z: float
    descends: wp.bool
    crossing: float
    hole: wp.bool


@wp.func
def read_ray(u: wp.vec3, reading: float, sensor: wp.vec3, height: float, level: wp.bool, rules: EdgeRules):
    """One edge ray's reading (:class:`RayReading`).

    Its hit ahead and above the surface, where it crosses the surface level, and whether it descends
    to it within range (over level ground) and passes over a hole there.
    """
    out = RayReading()
    depth_m = reading * rules.max_range
    out.hit = reading < 1.0
    out.hit_ahead = sensor[0] + depth_m * u[0]
    out.hit_z = height - depth_m * -u[2]
    to_surface = height / wp.where(-u[2] < rules.min_descent, rules.min_descent, -u[2])
    out.descends = u[2] < -rules.min_descent and height > 0.0 and to_surface < rules.max_range and level
    out.crossing = sensor[0] + to_surface * u[0]
    aside = sensor[1] + to_surface * u[1]
    below = not out.hit or out.hit_z < -rules.drop  # a miss, or a hit under the surface
    out.hole = out.descends and below and wp.abs(aside) <= rules.max_lateral
    return out


@wp.kernel
def edge_scan(
    direction: wp.array2d[wp.vec3],
    mount: wp.array[wp.vec3],
    steep_z: wp.array2d[float],
    depth: wp.array2d[float],
    rays: wp.array[wp.int32],
    steep_rays: wp.array[wp.int32],
    env_mask: wp.array[wp.bool],
    rules: EdgeRules,
    # outputs
    upper: wp.array[float],
    lower: wp.array[float],
    beyond: wp.array[float],
    last_hole: wp.array[float],
    face: wp.array2d[float],
    drops: wp.array2d[float],
):
    """What one scan per env says about the edges and the faces ahead (``LidarEdge.bounds``).

    Launch with ``dim = num_envs``.

    Args:
        direction: Each edge ray's direction in the level frame, shape [num_envs, R].
        mount: The sensor's position relative to the trunk in the level frame [m], shape [num_envs].
        steep_z: Each steep ray's vertical direction component in the level frame, shape [num_envs, S].
        depth: The scans, normalised depths, shape [num_envs, ray_count].
        rays: Index of each edge ray in a scan, shape [R].
        steep_rays: Index of each steep ray in a scan, shape [S].
        env_mask: The envs to read, shape [num_envs]; the others' outputs are left as they are.
        rules: The thresholds.
        upper: Output nearest surface crossing over a hole [m] (inf if none), shape [num_envs].
        lower: Output farthest ground hit nearer than ``upper`` [m] (-inf if none), shape [num_envs].
        beyond: Output nearest ground hit beyond ``upper`` [m] (inf if none), shape [num_envs].
        last_hole: Output farthest hole crossing nearer than ``beyond`` [m] (-inf if none), shape [num_envs].
        face: Output each edge ray's range to the face it hit [m] (inf if none), shape [num_envs, R].
        drops: Scratch, shape [num_envs, S].
    """
    e = wp.tid()
    if not env_mask[e]:
        return
    # the sensor's height: the median drop of the steep rays that hit the surface
    count = wp.int32(0)
    for s in range(steep_rays.shape[0]):
        reading = depth[e, steep_rays[s]]
        u_z = steep_z[e, s]
        if reading < 1.0 and u_z < -rules.min_descent:
            drops[e, count] = reading * rules.max_range * -u_z
            count += 1
    height = lower_median(drops, e, count)
    agree = wp.int32(0)
    for s in range(count):
        if wp.abs(drops[e, s] - height) <= rules.level_agreement:
            agree += 1
    level = float(agree) / float(steep_rays.shape[0]) >= rules.level_share
    sensor = mount[e]
    # the holes' nearest crossing, and each ray's face
    nearest = float(wp.inf)
    for r in range(rays.shape[0]):
        ray = read_ray(direction[e, r], depth[e, rays[r]], sensor, height, level, rules)
        if ray.hole:
            nearest = nan_min(nearest, ray.crossing)
        face[e, r] = wp.inf
        if ray.hit and height > 0.0 and wp.abs(ray.hit_z) > rules.drop:
            face[e, r] = finite_or(ray.hit_ahead, wp.inf, wp.inf, -wp.inf)
    nearest = finite_or(nearest, wp.inf, wp.inf, -_FLOAT_MAX)
    seen_hole = wp.isfinite(nearest)
    # the ground before the nearest crossing and beyond it (not a face's foot)
    farthest_before = float(-wp.inf)
    nearest_after = float(wp.inf)
    for r in range(rays.shape[0]):
        ray = read_ray(direction[e, r], depth[e, rays[r]], sensor, height, level, rules)
        hit_ahead = ray.hit_ahead
        ground = ray.descends and ray.hit and wp.abs(ray.hit_z) <= rules.drop and seen_hole
        if ground and hit_ahead < nearest:
            farthest_before = nan_max(farthest_before, hit_ahead)
        if ground and hit_ahead > nearest:
            on_face = wp.bool(False)
            for j in range(rays.shape[0]):
                if wp.abs(hit_ahead - face[e, j]) <= rules.face_foot:
                    on_face = True
            if not on_face:
                nearest_after = nan_min(nearest_after, hit_ahead)
    # the farthest hole short of the ground beyond
    farthest_hole = float(-wp.inf)
    for r in range(rays.shape[0]):
        ray = read_ray(direction[e, r], depth[e, rays[r]], sensor, height, level, rules)
        if ray.hole and ray.crossing < nearest_after:
            farthest_hole = nan_max(farthest_hole, ray.crossing)
    upper[e] = nearest
    lower[e] = finite_or(farthest_before, -wp.inf, wp.inf, -wp.inf)
    beyond[e] = finite_or(nearest_after, wp.inf, wp.inf, -wp.inf)
    last_hole[e] = finite_or(farthest_hole, -wp.inf, wp.inf, -wp.inf)


@wp.kernel
def edge_update(
    scan_face: wp.array2d[float],
    upper: wp.array[float],
    lower: wp.array[float],
    beyond: wp.array[float],
    last_hole: wp.array[float],
    travel: wp.array[float],
    env_mask: wp.array[wp.bool],
    dt: float,
    rules: EdgeRules,
    # in and out
    distance: wp.array[float],
    far_distance: wp.array[float],
    face: wp.array2d[float],
    face_speed: wp.array[float],
    face_age: wp.array[wp.int64],
    steps: wp.array2d[float],
):
    """Take one scan per masked env into its estimate (``LidarEdge.update``, after :func:`edge_scan`).

    Launch with ``dim = num_envs``.

    Args:
        scan_face: The scan's range of each edge ray to a face [m], shape [num_envs, R].
        upper: The scan's nearest hole crossing (:func:`edge_scan`) [m], shape [num_envs].
        lower: The scan's farthest ground before it [m], shape [num_envs].
        beyond: The scan's nearest ground beyond it [m], shape [num_envs].
        last_hole: The scan's farthest hole short of ``beyond`` [m], shape [num_envs].
        travel: The trunk's forward travel since the last scan from another source [m], shape [num_envs].
        env_mask: The envs whose scan is new, shape [num_envs]; the others are left as they are.
        dt: Time between two scans [s].
        rules: The thresholds.
        distance: Distance to the near edge [m], shape [num_envs], carried on in place.
        far_distance: Bound on the distance to the far edge from below [m], shape [num_envs], likewise.
        face: Each edge ray's range to a face at the last scan [m], shape [num_envs, R]: the scan's.
        face_speed: Forward speed from the faces' range rate [m/s], shape [num_envs], carried on.
        face_age: Scans since a face was last seen again, shape [num_envs], carried on.
        steps: Scratch, shape [num_envs, R].
    """
    e = wp.tid()
    if not env_mask[e]:
        return
    speed = face_speed[e]
    expected = speed * dt
    # the rays that see the same face again, as the speed held expects or (without one) at all
    consistent_any = wp.bool(False)
    for r in range(scan_face.shape[1]):
        step = face[e, r] - scan_face[e, r]
        raw = wp.isfinite(step) and wp.abs(step) <= rules.max_face_step
        if raw and wp.abs(step - expected) <= rules.face_step_tolerance:
            consistent_any = True
    fresh = (wp.isnan(expected) or face_age[e] >= wp.int64(rules.face_reacquire_steps)) and not consistent_any
    count = wp.int32(0)
    for r in range(scan_face.shape[1]):
        step = face[e, r] - scan_face[e, r]
        raw = wp.isfinite(step) and wp.abs(step) <= rules.max_face_step
        same = raw
        if not fresh:
            same = raw and wp.abs(step - expected) <= rules.face_step_tolerance
        if same:
            steps[e, count] = step
            count += 1
    seen = count > 0
    face_travel = lower_median(steps, e, count)
    age = wp.int64(0)
    if not seen:
        age = face_age[e] + wp.int64(1)
    held = float(wp.nan)
    if age <= wp.int64(rules.face_hold_steps):
        held = speed
    # the travel: the faces' range change, else at the speed held from them, else the other source's
    moved = finite_or(travel[e], 0.0, 0.0, 0.0)
    if wp.isfinite(held):
        moved = held * dt
    new_speed = held
    if seen:
        moved = face_travel
        new_speed = face_travel / dt
    before = distance[e]
    carried = before - moved
    bounded = nan_min(carried, upper[e])
    if wp.isfinite(bounded):
        bounded = nan_max(bounded, lower[e])
    new_distance = carried
    if before > 0.0:
        new_distance = bounded
    far_before = far_distance[e]
    far_carried = far_before - moved
    hole = float(-wp.inf)
    if wp.isfinite(beyond[e]):
        hole = last_hole[e]
    far_bounded = nan_max(finite_or(far_carried, -wp.inf, -wp.inf, -_FLOAT_MAX), hole)
    far_bounded = nan_max(far_bounded, bounded)
    if not wp.isfinite(bounded):
        far_bounded = wp.inf
    new_far = far_carried
    if far_before > 0.0:
        new_far = far_bounded
    distance[e] = new_distance
    far_distance[e] = new_far
    face_speed[e] = new_speed
    face_age[e] = age
    for r in range(scan_face.shape[1]):
        face[e, r] = scan_face[e, r]
