"""sim.world: command bounds, walls, friction, contacts, local map, determinism."""

import numpy as np
import pytest
from sim_reference import reference_step

import sim.pymunk_calls
from sim.world import CMD_HIGH, World, body_to_world, local_map_offsets, step_worlds, world_to_body


def one_robot(yaw=0.0, walls=()):
    w = World(bounds=(-10, -10, 10, 10))
    for r in walls:
        w.add_wall(*r)
    w.add_robot(0.0, 0.0, yaw)
    return w.finalize()


def test_frames_roundtrip_and_convention():
    # a point straight ahead of a robot facing +y is at world (0, d)
    assert np.allclose(body_to_world(np.array([1.0, 0.0]), np.float64(np.pi / 2)), [0.0, 1.0])
    assert np.allclose(world_to_body(np.array([0.0, 1.0]), np.float64(np.pi / 2)), [1.0, 0.0])
    v = np.random.default_rng(0).normal(size=(5, 2))
    yaw = np.random.default_rng(1).uniform(-3, 3, 5)
    assert np.allclose(world_to_body(body_to_world(v, yaw), yaw), v, atol=1e-14)


def test_command_bounds_enforced():
    w = one_robot(yaw=0.7)
    got = w.set_velocity_commands(np.array([[10.0, -5.0, 9.0]]))
    assert np.array_equal(got, [[2.0, -1.0, 1.5]])
    vb_max = np.zeros(3)
    for _ in range(50):
        w.step(1)
        vb = world_to_body(w.robot_vel, w.robot_yaw)[0]
        vb_max = np.maximum(vb_max, np.abs([vb[0], vb[1], w.robot_omega[0]]))
    vb = world_to_body(w.robot_vel, w.robot_yaw)[0]
    assert np.allclose([vb[0], vb[1], w.robot_omega[0]], [2.0, -1.0, 1.5], atol=1e-3)   # tracked
    assert np.all(vb_max <= CMD_HIGH + 1e-3)                                           # never beyond bounds
    for bad in (np.full((1, 3), np.nan), np.array([[np.inf, 0, 0]])):
        with pytest.raises(ValueError, match="finite"):
            w.set_velocity_commands(bad)
    with pytest.raises(ValueError, match="shape"):
        w.set_velocity_commands(np.zeros((2, 3)))


def test_robot_cannot_pass_through_wall():
    w = one_robot(walls=[(2.0, -3.0, 2.3, 3.0)])
    w.set_velocity_commands(np.array([[2.0, 0.0, 0.0]]))
    w.step(250)                                            # 5 s at full speed into the wall
    assert w.robot_pos[0, 0] + 0.4 <= 2.0 + 0.02           # front face stays at the wall
    assert w.contact_robot_wall[0]
    # the position controller cannot push it through either
    w.set_position_targets(np.array([[5.0, 0.0]]))
    w.step(250)
    assert w.robot_pos[0, 0] < 2.0


def test_box_slides_and_stops_by_friction():
    w = World(bounds=(-10, -10, 10, 10))
    mu = 0.5
    w.add_box(0.0, 0.0, mu=mu)
    w.finalize()
    w.boxes[0].velocity = (2.0, 0.0)
    w._read_state()
    w.step(100)
    expected = 2.0 ** 2 / (2 * mu * 9.81)                  # Coulomb: v0^2 / (2 mu g) = 0.408 m
    assert w.box_pos[0, 0] == pytest.approx(expected, rel=0.05)
    assert np.hypot(*w.box_vel[0]) < 1e-6


def test_robot_pushes_box_which_then_stops():
    w = World(bounds=(-10, -10, 10, 10))
    w.add_robot(0.0, 0.0, 0.0)
    w.add_box(0.7, 0.0)
    w.finalize()
    w.set_velocity_commands(np.array([[1.0, 0.0, 0.0]]))
    w.step(50)
    assert w.box_pos[0, 0] > 1.0 and w.contact_robot_box[0, 0]
    w.set_velocity_commands(np.zeros((1, 3)))
    w.step(50)
    x = w.box_pos[0, 0]
    w.step(50)
    assert np.hypot(*w.box_vel[0]) < 1e-6 and w.box_pos[0, 0] == x


def test_ball_bounces_off_wall():
    w = World(bounds=(-10, -10, 10, 10))
    w.add_wall(2.0, -3.0, 2.5, 3.0)
    w.add_ball(0.0, 0.0)
    w.finalize()
    w.ball.velocity = (4.0, 0.0)
    w.step(60)
    assert w.ball_vel[0] < -1.0 and w.ball_pos[0] < 1.75


def test_a_wall_stops_what_it_is_told_to_stop():
    """stops="all_but_ball": the ball passes, a robot and a box are stopped; stops="ball": the reverse.
    The raster (the robots' local map) holds the walls that stop robots."""
    for stops, ball_passes in (("all_but_ball", True), ("ball", False)):
        w = World(bounds=(-10, -10, 10, 10))
        w.add_wall(2.0, -6.0, 2.5, 6.0, stops=stops)
        w.add_robot(0.0, 3.0)
        w.add_box(0.0, -3.0)
        w.add_ball(0.0, 0.0)
        w.finalize()
        w.ball.velocity = (4.0, 0.0)
        w.boxes[0].velocity = (6.0, 0.0)
        w._read_state()
        for _ in range(120):
            w.set_velocity_commands([[2.0, 0.0, 0.0]])
            w.step(1)
        assert (w.ball_pos[0] > 2.5) == ball_passes
        assert (w.robot_pos[0, 0] > 2.5) == (not ball_passes) and (w.box_pos[0, 0] > 2.5) == (not ball_passes)
        assert w.raster.any() == (stops == "all_but_ball")
    with pytest.raises(ValueError, match="stops"):
        World().add_wall(0, 0, 1, 1, stops="robots")


def test_a_ball_off_the_flat_floor_rolls_back_and_on_it_feels_nothing():
    """set_ball_slope((-5, -5, 5, 5), 4.905): a ball at rest beyond x = 5 and y = 5 gains velocity back
    towards the flat floor in both axes, by (accel - rolling friction) * dt per physics step; one at rest
    on the flat floor stays at rest; each finds its way back inside."""
    def ball_at(x, y):
        w = World(bounds=(-10, -10, 10, 10))
        w.add_ball(x, y)
        w.set_ball_slope((-5.0, -5.0, 5.0, 5.0), 4.905)
        return w.finalize()
    w = ball_at(6.0, -6.0)
    w.step(1)
    friction = 0.05 * 9.81                             # add_ball's mu * g, m/s^2
    np.testing.assert_allclose(w.ball_vel, [-(4.905 - friction / np.sqrt(2)) * 0.02,
                                            (4.905 - friction / np.sqrt(2)) * 0.02], rtol=1e-6)
    w.step(200)
    assert (np.abs(w.ball_pos) < 5.0).all()
    still = ball_at(4.0, 4.0)
    still.step(50)
    assert still.ball_pos.tolist() == [4.0, 4.0] and still.ball_vel.tolist() == [0.0, 0.0]
    with pytest.raises(ValueError, match="needs a ball"):
        World().set_ball_slope((-1, -1, 1, 1), 1.0)
    for flat, accel, match in (((1, -1, -1, 1), 1.0, "flat"), ((-1, -1, 1, 1), 0.0, "accel"),
                               ((-1, -1, 1, 1), float("nan"), "accel")):
        w = World()
        w.add_ball(0.0, 0.0)
        with pytest.raises(ValueError, match=match):
            w.set_ball_slope(flat, accel)


def test_robot_robot_contact_recorded():
    w = World(bounds=(-10, -10, 10, 10))
    w.add_robot(0.0, 0.0, 0.0)
    w.add_robot(1.5, 0.0, np.pi)
    w.finalize()
    w.step(10)
    assert not w.contact_robot_robot.any()
    w.set_velocity_commands(np.array([[1.0, 0, 0], [1.0, 0, 0]]))   # head-on
    w.step(50)
    assert w.contact_robot_robot[0, 1] and w.contact_robot_robot[1, 0]
    assert np.hypot(*(w.robot_pos[0] - w.robot_pos[1])) >= 0.8 - 0.05   # soft contact: a few cm


def test_robot_ball_contact_recorded_and_ball_starts_with_its_velocity():
    w = World(bounds=(-10, -10, 10, 10))
    w.add_robot(0.0, 0.0, 0.0)
    w.add_robot(0.0, 3.0, 0.0)
    w.add_ball(2.0, 0.0, velocity=(1.5, -0.5))
    w.finalize()
    np.testing.assert_array_equal(w.ball_vel, [1.5, -0.5])
    w.ball.velocity = (0.0, 0.0)
    w._read_state()
    w.step(5)
    assert not w.contact_robot_ball.any()
    w.set_velocity_commands(np.array([[2.0, 0, 0], [0, 0, 0]]))         # robot 0 drives into the ball
    w.step(50)
    assert w.contact_robot_ball.tolist() == [True, False] and w.ball_vel[0] > 0.5
    w.clear_contacts()
    assert not w.contact_robot_ball.any()


def test_local_map_against_hand_built_map():
    # wall 1.0..1.6 m ahead, from 0.52 m right to 2.0 m left of a robot at the origin facing +x
    w = one_robot(walls=[(1.0, -0.52, 1.6, 2.0)])
    m = w.local_map(stride=1)[0]
    assert m.shape == (29, 19)
    expected = np.zeros((29, 19))
    expected[21:25, 6:19] = 1.0        # x = 1.05..1.50 (i = 14 + 7..10), y = -0.45..1.35 (j = 6..18)
    assert np.array_equal(m, expected)
    # robot facing +y: body (x, y) is world (-y, x); a wall at world x in [-0.52, 2.0], y in [1.0, 1.6]
    w2 = one_robot(yaw=np.pi / 2, walls=[(-0.52, 1.0, 2.0, 1.6)])
    m2 = w2.local_map(stride=1)[0]
    expected2 = np.zeros((29, 19))
    expected2[21:25, 0:13] = 1.0       # body y = -x_world in [-2.0, 0.52] -> j = 0..12 (y = -1.35..0.45)
    assert np.array_equal(m2, expected2)
    # coarse stride keeps every other point of the same grid
    assert np.array_equal(w.local_map(stride=2)[0], expected[::2, ::2])
    assert local_map_offsets(2).shape == (15, 10, 2)
    # outside the world bounds reads as wall
    w3 = World(bounds=(-1.0, -10, 10, 10))
    w3.add_robot(0.0, 0.0, 0.0)
    w3.finalize()
    m3 = w3.local_map()[0]
    assert m3[:7].all() and not m3[8:].any()          # x <= -1.05 outside, x >= -0.9 free


def _run(seed):
    rng = np.random.default_rng(seed)
    w = World(bounds=(-10, -10, 10, 10))
    w.add_wall(3.0, -5.0, 3.5, 5.0)
    for k in range(3):
        w.add_robot(k * 1.2, 0.0, 0.1 * k)
    w.add_box(0.0, 2.0)
    w.finalize()
    traj = []
    for _ in range(40):
        w.set_velocity_commands(rng.uniform(-3, 3, size=(3, 3)))
        w.step(5)
        traj.append(np.concatenate([w.robot_pos.ravel(), w.robot_yaw, w.robot_vel.ravel(), w.box_pos.ravel()]))
    return np.array(traj)


def test_same_inputs_give_bit_identical_trajectories():
    a, b = _run(7), _run(7)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, _run(8))


def test_finalized_world_refuses_edits_and_bad_walls():
    w = one_robot()
    with pytest.raises(ValueError, match="finalized"):
        w.add_robot(1, 1)
    with pytest.raises(ValueError, match="xmax > xmin"):
        World().add_wall(1, 0, 0, 1)


# ---- batched stepping: bit for bit the per-world loop it replaced ---------------------------------
def _scenes():
    """Five small worlds: walls, robots close enough to collide, a box, a ball, one world without robots."""
    specs = [dict(walls=[(2.0, -3.0, 2.3, 3.0)], robots=[(0.0, 0.0, 0.0), (1.0, 0.9, 0.3), (0.2, -1.0, -2.0)],
                  box=(1.0, -2.0)),
             dict(walls=[(-3.0, 1.5, 3.0, 1.8)], robots=[(0.0, 0.0, 1.2), (0.0, -1.0, -1.9)], ball=(0.5, 0.5)),
             dict(walls=[], robots=[(0.0, 0.0, 0.5)]),
             dict(walls=[(1.0, -2.0, 1.3, 2.0)], robots=[], ball=(0.0, 0.0)),
             dict(walls=[(-0.5, 2.0, 0.5, 2.3)], robots=[(-1.0, 0.0, 0.0), (1.0, 0.0, np.pi), (0.0, 1.0, -1.6),
                                                         (0.0, -1.0, 1.6)])]
    worlds = []
    for spec in specs:
        w = World(bounds=(-6, -6, 6, 6))
        for rect in spec["walls"]:
            w.add_wall(*rect)
        for r in spec["robots"]:
            w.add_robot(*r)
        if "box" in spec:
            w.add_box(*spec["box"])
        if "ball" in spec:
            w.add_ball(*spec["ball"])
        worlds.append(w.finalize())
        if w.ball is not None:
            w.ball.velocity = (3.0, -1.0)
            w._read_state()
    return worlds


def _same_bits(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def test_step_worlds_is_bit_identical_to_the_per_world_loop(monkeypatch):
    """step_worlds of a batch, each world's own step() and the per-world loop it replaced
    (tests/sim_reference.py), also with pymunk's public API only (sim.pymunk_calls.PublicCalls),
    leave every world with the same bits: state, poses, velocities, contacts, time."""
    batched, alone, reference = _scenes(), _scenes(), _scenes()
    monkeypatch.setattr(sim.pymunk_calls, "FAST", False)
    public = _scenes()
    monkeypatch.undo()
    assert type(public[0]._calls) is sim.pymunk_calls.PublicCalls
    assert type(batched[0]._calls) is (sim.pymunk_calls.FastCalls if sim.pymunk_calls.FAST
                                       else sim.pymunk_calls.PublicCalls)
    rng = np.random.default_rng(3)
    touched = 0
    for k in range(36):
        n = (5, 1, 3)[k % 3]
        for copies in zip(batched, alone, reference, public):
            R = len(copies[0].robots)
            if R == 0:
                continue
            w0 = copies[0]
            if (k // 6 + len(w0.walls)) % 2:            # position targets (another gain on world 2) ...
                targets = w0.robot_pos + rng.uniform(-2.5, 2.5, size=(R, 2))
                kp = 1.5 if R == 1 else 2.0
                for w in copies:
                    w.set_position_targets(targets, kp=kp)
            else:                                      # ... or velocity commands
                cmd = rng.uniform(-3, 3, size=(R, 3))
                for w in copies:
                    w.set_velocity_commands(cmd)
            if k % 2:
                for w in copies:
                    w.clear_contacts()
        step_worlds(batched, n)
        step_worlds(public[:3], n)                     # a mixed batch of tracking and velocity commands ...
        step_worlds(public[3:], n)                     # ... and one without robots first
        for w in alone:
            w.step(n)
        for w in reference:
            reference_step(w, n)
        for copies in zip(batched, alone, reference, public):
            for w in copies[1:]:
                for name in ("_state", "robot_pos", "robot_yaw", "robot_vel", "robot_omega", "box_pos", "box_yaw",
                             "box_vel", "contact_robot_wall", "contact_robot_robot", "contact_robot_box",
                             "contact_robot_ball"):
                    assert _same_bits(getattr(w, name), getattr(copies[0], name)), (k, name)
                if w.ball is not None:
                    assert _same_bits(w.ball_pos, copies[0].ball_pos) and _same_bits(w.ball_vel, copies[0].ball_vel)
                assert w.time == copies[0].time
            touched += int(copies[0].contact_robot_wall.any() or copies[0].contact_robot_robot.any()
                           or copies[0].contact_robot_box.any())
    assert touched >= 10                               # contacts were exercised
    with pytest.raises(ValueError, match="finalize"):
        step_worlds([World()])
    step_worlds([])                                    # nothing to do


def test_step_worlds_with_a_sloped_ball_is_bit_identical_alone_and_in_a_batch():
    """A ball on a slope (with robots pushing it, and in a world without robots) steps to the same bits
    in a batch with an unsloped world as alone."""
    def scenes():
        out = []
        for robots, slope in (([(4.0, 0.0, 0.0)], True), ([], True), ([(0.0, 0.0, 0.5)], False)):
            w = World(bounds=(-10, -10, 10, 10))
            w.add_wall(-6.0, 5.0, 6.0, 5.5, stops="all_but_ball")
            for r in robots:
                w.add_robot(*r)
            w.add_ball(4.9, 0.3)
            if slope:
                w.set_ball_slope((-5.0, -4.0, 5.0, 4.0), 4.905)
            out.append(w.finalize())
            w.ball.velocity = (1.0, 3.0)
            w._read_state()
        return out
    batched, alone = scenes(), scenes()
    for k in range(20):
        for w in (batched[0], alone[0], batched[2], alone[2]):
            w.set_velocity_commands([[2.0, 0.3 * (k % 3 - 1), 0.1]])
        step_worlds(batched, 5)
        for w in alone:
            w.step(5)
    for a, b in zip(batched, alone):
        assert _same_bits(a._state, b._state) and _same_bits(a.ball_pos, b.ball_pos)
    assert batched[0].ball_pos[0] > 5.0 or batched[0].ball_pos[1] > 4.0 or batched[1].ball_pos[1] > 4.0
