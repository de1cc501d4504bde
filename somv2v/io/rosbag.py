"""ROS 1 (.bag) and ROS 2 (sqlite3 or mcap storage) bags through `rosbags`' AnyReader.

Clouds: sensor_msgs/PointCloud2 topics mapped to vehicles (`/car1/points=Car1`), decoded by
somv2v.io.pointcloud2 (any field layout). Poses, per vehicle, from either
  - a nav_msgs/Odometry topic (`/car1/odom=Car1`): pose of child_frame_id in the world,
    twist (in child_frame_id, ROS convention) rotated into the world; or
  - /tf and /tf_static: the chain from the world frame to the cloud's header.frame_id,
    each edge interpolated at the cloud's stamp.
A static mount (body -> sensor) is applied after the odometry pose: --mount if given, else the bag's
/tf chain from the Odometry's child_frame_id to the clouds' frame where it has one (the tf chain of
the /tf poses already ends at the sensor frame, so there it is identity unless given). A /tf edge
with one transform in the whole bag is held as a static one. One LiDAR topic a vehicle.
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from .errors import LogFormatError, need, shared_stamps
from .frames import pose_matrix
from .pointcloud2 import xyz
from .timeline import Loader, PoseTrack, SensorFrame, attach_poses, diff_velocity, pose_frames

CLOUD = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2")
ODOM = ("nav_msgs/msg/Odometry", "nav_msgs/Odometry")
TF = ("tf2_msgs/msg/TFMessage", "tf2_msgs/TFMessage")
log = logging.getLogger("somv2v.io")


def _stamp(h) -> int:
    return int(h.stamp.sec) * 1_000_000_000 + int(getattr(h.stamp, "nanosec", getattr(h.stamp, "nsec", 0)))


def _T(tr) -> np.ndarray:
    q = tr.rotation
    return pose_matrix((tr.translation.x, tr.translation.y, tr.translation.z), (q.x, q.y, q.z, q.w))


def _norm(msgtype: str) -> str:
    return msgtype.replace("/msg/", "/")


class TfTree:
    """/tf and /tf_static edges: lookup(world, frame, t) composes the chain at time t."""

    def __init__(self):
        self.edges: dict[str, dict] = {}    # child -> {parent, stamps, poses, static}

    def add(self, ts, static: bool):
        child, parent = ts.child_frame_id.lstrip("/"), ts.header.frame_id.lstrip("/")
        e = self.edges.setdefault(child, {"parent": parent, "stamps": [], "poses": [], "static": static})
        if e["parent"] != parent:
            # tf2 would follow the newest parent; the first was kept for the whole log, 5 m off in a logs review
            # (31st session): a tree that changes shape is two publishers of one frame, not a pose to guess at. It
            # stops the import only if a sweep's chain goes through that frame (lookup): a camera frame reparented
            # must not refuse a LiDAR whose chain is intact (the re-read of the change)
            e.setdefault("conflict", f"/tf: frame {child!r} has two parents, {e['parent']!r} and then {parent!r} (at "
                                     f"t = {_stamp(ts.header) / 1e9:.3f} s): two nodes publish it? (one parent a frame)")
            return
        e["stamps"].append(_stamp(ts.header))
        e["poses"].append(_T(ts.transform))

    def finish(self):
        for child, e in self.edges.items():
            e["track"] = PoseTrack(np.array(e["stamps"]), np.array(e["poses"]), name=f"/tf {e['parent']}->{child}")
            # a static edge is the newest one sent, as tf2 latches it: a corrected mount re-published on
            # /tf_static lost to the first, wrong one, 2 m off on every point (a logs review, 31st session)
            e["static_pose"] = e["poses"][-1]
            if e["static"] and any(not np.allclose(p, e["static_pose"], atol=1e-9) for p in e["poses"][:-1]):
                log.warning("/tf_static %s->%s: sent %d times with different values; the last is used for the whole "
                            "log (as tf2 does)", e["parent"], child, len(e["poses"]))
            if not e["static"] and len(e["stamps"]) == 1:
                # one transform on /tf (a map->odom published once): held for the whole log, as if on /tf_static;
                # it cut the import to the half second around it (a logs probe, 22nd session)
                e["static"] = True
                log.warning("/tf %s->%s: one transform in the whole bag; held for every sweep, as on /tf_static",
                            e["parent"], child)

    def chain(self, frame: str) -> list[str]:
        """``frame`` and its parents up to the root of its tree (stopping at a loop), whatever the edges' times."""
        out, seen = [frame], set()
        while frame in self.edges and frame not in seen:
            seen.add(frame)
            frame = self.edges[frame]["parent"]
            out.append(frame)
        return out

    def root(self, frame: str) -> str:
        return self.chain(frame)[-1]

    def lookup(self, world: str, frame: str, stamp_ns: int) -> np.ndarray:
        T, f, seen = np.eye(4), frame, set()
        while f != world:
            e = self.edges.get(f)
            if e is None or f in seen:
                raise LogFormatError(f"/tf: no transform from {world!r} to {frame!r} (the chain stops at {f!r})")
            if "conflict" in e:
                raise LogFormatError(e["conflict"])   # on every sweep's chain: none is posed, the import stops
            seen.add(f)
            T = (e["static_pose"] if e["static"] else e["track"].at(stamp_ns)) @ T
            f = e["parent"]
        return T


def _cloud_header(raw, ros1: bool):
    """(stamp_ns, frame_id) from the serialized bytes of a message that starts with std_msgs/Header,
    without deserializing its (large) point data; None if the bytes do not look like one."""
    import struct
    b = memoryview(raw)
    try:
        if ros1:                      # seq, secs, nsecs, string (uint32 length, no NUL)
            _, sec, nsec, n = struct.unpack_from("<IIII", b, 0)
            return sec * 1_000_000_000 + nsec, bytes(b[16:16 + n]).decode()
        if b[1] not in (0, 1):        # CDR encapsulation: 0x0000 big-endian, 0x0001 little-endian
            return None
        e = "<" if b[1] == 1 else ">"
        sec, nsec, n = struct.unpack_from(e + "iII", b, 4)
        return sec * 1_000_000_000 + nsec, bytes(b[16:16 + n]).rstrip(b"\0").decode()
    except (struct.error, UnicodeDecodeError):
        return None


def parse_pointcloud2(raw, ros1: bool):
    """The fields of a serialized sensor_msgs/PointCloud2 as a dict, its data a view into `raw` (no copy,
    no per-field objects); None if the bytes do not parse, and the caller falls back to rosbags."""
    import struct
    b = memoryview(raw).cast("B")
    try:
        if ros1:
            e, o = "<", 4                      # after header.seq
        else:
            if b[0] != 0 or b[1] not in (0, 1):
                return None
            e, o = ("<" if b[1] == 1 else ">"), 4

        def align(o, n):                       # CDR aligns to the size, counted after the 4-byte encapsulation
            return o if ros1 else 4 + (o - 4 + n - 1) // n * n

        def string(o):
            o = align(o, 4)
            (n,) = struct.unpack_from(e + "I", b, o)
            return bytes(b[o + 4:o + 4 + n]).rstrip(b"\0").decode(), o + 4 + n
        sec, nsec = struct.unpack_from(e + "iI" if not ros1 else "<II", b, o)
        frame, o = string(o + 8)
        o = align(o, 4)
        height, width, nf = struct.unpack_from(e + "III", b, o)
        o += 12
        fields = []
        for _ in range(nf):
            name, o = string(o)
            o = align(o, 4)
            (off,) = struct.unpack_from(e + "I", b, o)
            dt = b[o + 4]
            o = align(o + 5, 4)
            (cnt,) = struct.unpack_from(e + "I", b, o)
            o += 4
            fields.append({"name": name, "offset": off, "datatype": dt, "count": cnt})
        big = b[o]
        o = align(o + 1, 4)
        step, row, n = struct.unpack_from(e + "III", b, o)
        o += 12
        if o + n > len(b) or nf > 1000:
            return None
    except (struct.error, UnicodeDecodeError, IndexError):
        return None
    return {"stamp_ns": sec * 1_000_000_000 + nsec, "frame_id": frame, "height": height, "width": width,
            "fields": fields, "is_bigendian": bool(big), "point_step": step, "row_step": row, "data": b[o:o + n]}


class RosCloudLoader(Loader):
    """The second read of a bag: decode only the PointCloud2 messages the frame clock kept."""

    def __init__(self, path, topics):
        self.path, self.topics = path, set(topics)

    def stream(self, keys):
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
        want = set(keys)
        count = {}
        with AnyReader([self.path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
            conns = [c for c in reader.connections if c.topic in self.topics]
            for conn, _t, raw in reader.messages(connections=conns):
                i = count[conn.topic] = count.get(conn.topic, -1) + 1
                if (conn.topic, i) in want:
                    # the bytes parsed in place (a view of the data); rosbags' deserializer if they do not parse
                    msg = parse_pointcloud2(raw, _is_ros1(conn)) or reader.deserialize(raw, conn.msgtype)
                    yield (conn.topic, i), xyz(msg, f"{self.path}: {conn.topic}")


def _parse_map(text_or_dict, what: str, bare: bool = False) -> dict:
    """{topic: vehicle} of '/topic=Vehicle,...'; with ``bare``, a '/topic' alone maps to None (the topic of each
    vehicle's own bag, BAG=Vehicle)."""
    if isinstance(text_or_dict, dict):
        return dict(text_or_dict)
    out = {}
    for item in filter(None, (text_or_dict or "").split(",")):
        topic, sep, vehicle = item.partition("=")
        if not topic or (sep and not vehicle) or (not sep and not bare):
            raise LogFormatError(f"{what} {item!r}: use /topic=Vehicle[,/topic=Vehicle]"
                                 + (" (a bare /topic is for one bag a vehicle: BAG=Vehicle)" if topic and not sep
                                    else ""))
        out[topic.strip()] = vehicle.strip() if sep else None
    return out


def vehicle_maps(topic_map, odom_map, vehicle: str):
    """--map and --odom for one vehicle's own bag (BAG=Vehicle, as each car records its own): its bare topics
    and those mapped to it, all to ``vehicle``. Two per-car bags could not be combined: the =Vehicle of a bag
    was ignored and --map applied to both (a logs review, 31st session)."""
    out = []
    for text, what in ((topic_map, "--map"), (odom_map, "--odom")):
        m = _parse_map(text, what, bare=True)
        out.append({t: vehicle for t, v in m.items() if v in (None, vehicle)})
    if not out[0]:
        raise LogFormatError(f"--map names no LiDAR topic for {vehicle}'s bag: give its topic (--map /points, the "
                             f"same in each vehicle's bag, or /points={vehicle})")
    return out


def _is_ros1(conn) -> bool:
    # rosbags' connections of a ROS 1 bag carry a Ros1 extension (md5sum, callerid)
    return type(conn.ext).__name__.startswith("ConnectionExtRosbag1")


def _deserialize(reader, raw, conn, path):
    try:
        return reader.deserialize(raw, conn.msgtype)
    except Exception as exc:
        raise LogFormatError(f"{path}: {conn.topic}: undecodable message ({exc})") from None


def _unreadable_hint(p: Path, exc: Exception) -> str:
    """What a user can do about a bag rosbags cannot open (a logs review, 31st session: the bare KeyError
    'unknown' of a topic whose type the recorder lacked, and unfinished recordings, told nothing)."""
    if isinstance(exc, KeyError) and exc.args == ("unknown",):
        return ("; a topic's message type is stored as 'unknown' (rosbag2 does so for a type the recorder did not "
                "have), and rosbags cannot open such a bag: rewrite it without that topic (`ros2 bag convert`) or "
                "record with the type's package sourced")
    if p.name.endswith(".active") or any(w in str(exc).lower() for w in ("index", "truncat", "unexpected end",
                                                                        "chunk", "magic", "footer")):
        tool = "ros2 bag reindex" if p.is_dir() else "rosbag reindex"
        return f"; an unfinished recording? `{tool}` rebuilds a bag whose recorder was stopped"
    return ""


def read(path, topic_map, odom_map=None, world_frame: str | None = None, mount: np.ndarray | None = None,
         worlds: dict | None = None):
    """{vehicle: [SensorFrame]} with poses, from a ROS 1 or ROS 2 bag; ``worlds`` (if given) gets each vehicle's
    world frame, for the check across several bags (one_world)."""
    rb = need("rosbags.highlevel", "ROS bag import")
    from rosbags.typesys import Stores, get_typestore
    clouds = _parse_map(topic_map, "--map")
    odoms = _parse_map(odom_map, "--odom")
    if not clouds:
        raise LogFormatError("ROS bag import: --map /cloud/topic=Vehicle is required")
    by_vehicle: dict = {}
    for t, v in clouds.items():
        by_vehicle.setdefault(v, []).append(t)
    for v, ts in by_vehicle.items():
        if len(ts) > 1:
            # their sweeps were interleaved as one sensor's, posed with whichever frame came first: one LiDAR's
            # sweeps dropped, the other's up to tens of metres off (a logs probe, 22nd session)
            raise LogFormatError(f"--map: {v} is given {len(ts)} LiDAR topics ({', '.join(ts)}); a vehicle has one "
                                 f"(merging sensors is not supported): map one of them, or each to a vehicle name")
    p = Path(path)
    if not p.exists():
        raise LogFormatError(f"{path}: no such bag")
    try:
        reader = rb.AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # rosbags raises its own AnyReaderError / ReaderError family
        first = (str(exc).strip().splitlines() or [""])[0]   # one line: a broken metadata.yaml reported five
        raise LogFormatError(f"{path}: not a readable ROS bag ({type(exc).__name__}: {first}){_unreadable_hint(p, exc)}") from None
    try:
        have = {c.topic: c.msgtype for c in reader.connections}
        for t in list(clouds) + list(odoms):
            if t not in have:
                raise LogFormatError(f"{path}: topic {t} is not in the bag (have {', '.join(sorted(have))})")
        for t in clouds:
            if have[t] not in CLOUD:
                raise LogFormatError(f"{path}: topic {t} is {have[t]}, not sensor_msgs/PointCloud2")
        for t in odoms:
            if have[t] not in ODOM:
                raise LogFormatError(f"{path}: topic {t} is {have[t]}, not nav_msgs/Odometry")
        tf_topics = [t for t, ty in have.items() if ty in TF and t in ("/tf", "/tf_static")]
        want = set(clouds) | set(odoms) | set(tf_topics)
        frames = {v: [] for v in clouds.values()}
        cloud_frame = {}
        count = {}
        loader = RosCloudLoader(p, clouds)
        odom_rows = {v: ([], [], [], set(), set()) for v in odoms.values()}   # stamps, poses, twists, child, frame
        tf = TfTree()
        conns = [c for c in reader.connections if c.topic in want]
        for conn, _t, raw in reader.messages(connections=conns):
            if conn.topic in clouds:
                # first pass: stamps only (the points are decoded in the second pass, for kept frames);
                # the first cloud of a topic is decoded in full, to stop at a bad layout right away
                v = clouds[conn.topic]
                i = count[conn.topic] = count.get(conn.topic, -1) + 1
                head = None if i == 0 else _cloud_header(raw, _is_ros1(conn))
                if head is None:
                    msg = _deserialize(reader, raw, conn, path)
                    xyz(msg, f"{path}: {conn.topic}")
                    head = (_stamp(msg.header), msg.header.frame_id)
                frames[v].append(SensorFrame(head[0], None, source=conn.topic, loader=loader, key=(conn.topic, i)))
                fid = head[1].lstrip("/")
                if cloud_frame.setdefault(v, fid) != fid:
                    raise LogFormatError(f"{path}: {conn.topic}: header.frame_id changes from {cloud_frame[v]!r} to "
                                         f"{fid!r} (message {i}); every sweep is posed by its topic's one frame")
                continue
            msg = _deserialize(reader, raw, conn, path)
            try:
                _add_pose(msg, conn, odoms, odom_rows, tf)
            except ValueError as exc:   # a zero / NaN quaternion
                raise LogFormatError(f"{path}: {conn.topic}: {exc}") from None
    finally:
        reader.close()
    return _with_poses(path, frames, cloud_frame, odom_rows, tf, world_frame, mount, worlds)


def _add_pose(msg, conn, odoms, odom_rows, tf):
    """An Odometry (world pose of the body, twist in the body frame) or a TFMessage."""
    if conn.topic in odoms:
        st, po, ve, child, world = odom_rows[odoms[conn.topic]]
        child.add(msg.child_frame_id.lstrip("/"))
        world.add(msg.header.frame_id.lstrip("/"))
        pp, tw = msg.pose.pose, msg.twist.twist
        T = pose_matrix((pp.position.x, pp.position.y, pp.position.z),
                        (pp.orientation.x, pp.orientation.y, pp.orientation.z, pp.orientation.w))
        st.append(_stamp(msg.header))
        po.append(T)
        ve.append(T[:3, :3] @ np.array([tw.linear.x, tw.linear.y, tw.linear.z]))
    else:
        for ts in msg.transforms:
            tf.add(ts, conn.topic == "/tf_static")


def _odom_mount(path, v, child: set, cloud: str, tf: TfTree, stamps_ns):
    """body -> sensor of an Odometry-posed vehicle without --mount: the bag's /tf chain from the odometry's
    child_frame_id (the body) to the clouds' frame, where it has one. The body's pose was taken as the
    sensor's (a logs probe, 22nd session: a base_link -> velodyne mount of 1.7 m on /tf_static ignored, every
    point 1.7 m off; a rear-facing LiDAR would have been mirrored)."""
    if len(child) > 1:
        raise LogFormatError(f"{path}: the Odometry of {v} names several child frames ({', '.join(sorted(child))})")
    body = next(iter(child), "")
    if body == cloud:
        return None
    if not body:
        log.warning("%s: %s's Odometry names no child_frame_id: the sensor is taken at the body's pose; give --mount "
                    "x,y,z[,yaw] if it is not", path, v)
        return None
    if body not in tf.chain(cloud):   # is there a chain at all (whatever its times)?
        log.warning("%s: %s's clouds are in %r, its Odometry is of %r, and /tf does not link them: the sensor is "
                    "taken at the body's pose; give --mount x,y,z[,yaw] if it is not", path, v, cloud, body)
        return None
    # a mount edge on /tf (not /tf_static) may begin after the first sweep: the first sweep where the chain has
    # a transform gives the mount (review, 22nd session: looked up at the first sweep only, it was dropped)
    for t in stamps_ns:
        try:
            M = tf.lookup(body, cloud, t)
        except LogFormatError:
            continue
        log.info("%s: %s's LiDAR mount from /tf: %s -> %s at (%.3f, %.3f, %.3f) m", path, v, body, cloud, *M[:3, 3])
        return M
    log.warning("%s: /tf links %s's Odometry frame %r to its clouds' %r, but with no transform near any sweep: the "
                "sensor is taken at the body's pose; give --mount x,y,z[,yaw] if it is not", path, v, body, cloud)
    return None


def one_world(path, worlds: dict) -> None:
    """Every vehicle posed in one frame: Odometry in car1/odom and car2/odom (or /tf trees of two roots) put
    both cars' points into one world whose origins are unrelated, without a word (a logs review, 31st
    session). An unnamed frame ('') is not compared."""
    named = {v: w for v, w in worlds.items() if w}
    if len(set(named.values())) > 1:
        raise LogFormatError(f"{path}: the vehicles are posed in different frames ("
                             + ", ".join(f"{v} in {w!r}" for v, w in sorted(named.items()))
                             + "): their points would share one world by accident; give poses in one frame "
                               "(--world-frame F, when /tf links the trees)")


TWIST_WINDOW_NS = 200_000_000   # the twist and the poses' velocity are compared over this window


def _check_twist(path, v, track: PoseTrack) -> None:
    """An Odometry twist that disagrees with its own poses is left out (the velocity is then differentiated from
    the poses), with a warning: localisers that publish an all-zero twist, or a twist in another frame, gave a
    moving car the wrong velocity and so the wrong Doppler, silently (a logs review, 31st session). They
    disagree when the median difference is over 0.5 m/s and a quarter of the median speed."""
    s = track.stamps_ns
    if len(s) < 3:
        return
    pos = track.poses[:, :3, 3]
    # both over a window of 0.2 s (at least the neighbours): at 50-100 Hz a parked car's 1 cm position jitter,
    # differentiated sample to sample, read as 0.5-1 m/s and threw a right zero twist away (the re-read)
    lo = np.minimum(np.searchsorted(s, s - TWIST_WINDOW_NS // 2, "left"), np.maximum(np.arange(len(s)) - 1, 0))
    hi = np.maximum(np.searchsorted(s, s + TWIST_WINDOW_NS // 2, "right") - 1, np.minimum(np.arange(len(s)) + 1,
                                                                                         len(s) - 1))
    dt = (s[hi] - s[lo]) / 1e9
    ok = dt > 0
    if ok.sum() < 3:
        return
    diff = (pos[hi[ok]] - pos[lo[ok]]) / dt[ok, None]
    cum = np.vstack([np.zeros(3), np.cumsum(track.velocities, axis=0)])
    twist = (cum[hi[ok] + 1] - cum[lo[ok]]) / (hi[ok] - lo[ok] + 1)[:, None]   # its mean over the same window
    off = float(np.median(np.linalg.norm(twist - diff, axis=1)))
    speed = float(np.median(np.linalg.norm(diff, axis=1)))
    if off > max(0.5, 0.25 * speed):
        log.warning("%s: the Odometry twist of %s disagrees with its poses (median difference %.2f m/s at a median "
                    "speed of %.2f m/s from the poses): the velocity is taken from the poses", path, v, off, speed)
        track.velocities = None


def _with_poses(path, frames, cloud_frame, odom_rows, tf, world_frame, mount, out_worlds=None):
    tf.finish()
    world_frame = world_frame.lstrip("/") if world_frame else world_frame   # tf frame ids are read without it
    worlds = {}
    for v, fr in frames.items():
        if not fr:
            raise LogFormatError(f"{path}: no PointCloud2 messages for {v}")
        if v in odom_rows:
            st, po, ve, child, odom_world = odom_rows[v]
            if not st:
                raise LogFormatError(f"{path}: no Odometry messages for {v}")
            if len(odom_world) > 1:
                raise LogFormatError(f"{path}: the Odometry of {v} is in several frames "
                                     f"({', '.join(sorted(odom_world))})")
            worlds[v] = next(iter(odom_world))
            if world_frame and worlds[v] and worlds[v] != world_frame:
                # it was ignored: --world-frame picks the root of /tf lookups, an Odometry is in its own frame
                raise LogFormatError(f"{path}: --world-frame {world_frame!r}, but the Odometry of {v} is in "
                                     f"{worlds[v]!r} (Odometry poses are taken in their own frame)")
            n_same = shared_stamps(st)
            if n_same:   # as the clouds' check (timeline.align): unset header stamps
                raise LogFormatError(f"{path}: {n_same + 1} of {len(st)} Odometry messages of {v} share a stamp "
                                     f"(header stamps unset?)")
            body_to_sensor = mount if mount is not None else _odom_mount(path, v, child, cloud_frame[v], tf,
                                                                         [f.stamp_ns for f in fr])
            # the twist is of child_frame_id (the body); the mount's lever arm is ignored (its yaw-rate term)
            track = PoseTrack(np.array(st), np.array(po), np.array(ve), name=f"odometry of {v}")
            _check_twist(path, v, track)
            attach_poses(fr, track, body_to_sensor)
        else:
            if not tf.edges:
                raise LogFormatError(f"{path}: no pose for {v}: no /tf in the bag and no --odom topic for it")
            world = worlds[v] = world_frame or tf.root(cloud_frame[v])
            if world_frame is None and world == cloud_frame[v]:
                # the cloud's frame has no parent on /tf (on no edge, or only in a loop): every scan would get the
                # identity pose (the world = the sensor) and a velocity of 0, silently (review, eighteenth session)
                frames_seen = sorted({f for e in tf.edges.items() for f in (e[0], e[1]["parent"])})
                raise LogFormatError(f"{path}: no pose for {v}: its clouds' frame {cloud_frame[v]!r} has no parent "
                                     f"on /tf (frames: {', '.join(frames_seen[:8])}{' ...' if len(frames_seen) > 8 else ''})"
                                     f"; give --odom, --world-frame, or a bag whose /tf reaches it")
            M = np.eye(4) if mount is None else mount

            def set_pose(f, v=v, M=M, world=world):
                f.pose = tf.lookup(world, cloud_frame[v], f.stamp_ns) @ M
            pose_frames(fr, set_pose, f"{path}: /tf for {v}")
    one_world(path, worlds)
    if out_worlds is not None:
        out_worlds.update(worlds)
    return frames
