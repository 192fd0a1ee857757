#!/usr/bin/env python3
"""Reference trajectories for the Rust environments' parity tests.

Writes <out>/<env>.json for hopper, walker2d, half_cheetah, humanoid (gymnasium's
v4 envs, run on the original MJCF files) and centipede_four/six/ten (the step of
docs/sources.md §3, implemented here on the `mujoco` bindings).

Run it through make_fixtures.sh, which builds the pinned venv and points the
bindings at Debian's libmujoco. This script refuses to run when the libmujoco
mapped into the process is not the one given with --expect-lib.

  make_fixtures.py --out DIR --expect-lib PATH [--lib-label TEXT]
  make_fixtures.py --compare DIR_A DIR_B      # drift report between two runs
"""

import argparse
import hashlib
import json
import math
import os
import subprocess
import sys
import warnings

N_CASES = 3
N_STEPS = 120
ACTION_SCALE = 0.8  # actions are drawn from centre +- 0.8 * half-width of ctrlrange
ACTION_SEED_OFFSET = 1000  # action stream of case k uses default_rng(1000 + k)

# env name -> (gymnasium id, original model file, reset noise kind)
#   "uniform": qpos += U(+-s), qvel += U(+-s); "normal_vel": qpos += U(+-s), qvel += s*N(0,1)
GYM_ENVS = {
    "hopper": ("Hopper-v4", "hopper.xml", "uniform"),
    "walker2d": ("Walker2d-v4", "walker2d.xml", "uniform"),
    "half_cheetah": ("HalfCheetah-v4", "half_cheetah.xml", "normal_vel"),
    "humanoid": ("Humanoid-v4", "humanoid.xml", "uniform"),
}

# env name -> (original model file, leg count)
CENTIPEDES = {
    "centipede_four": ("CentipedeFour.xml", 4),
    "centipede_six": ("CentipedeSix.xml", 6),
    "centipede_ten": ("CentipedeTen.xml", 10),
}
CENTIPEDE_FRAME_SKIP = 5
CENTIPEDE_ANKLE_INIT_DEG = 60.0  # ankles are limited to 30..100 degrees; qpos0 (0) is outside
CENTIPEDE_QPOS_NOISE = 0.1  # U(+-0.1) on every qpos entry
CENTIPEDE_QVEL_NOISE = 0.1  # 0.1 * N(0, 1) on every qvel entry
CENTIPEDE_HEIGHT_RANGE = (0.35, 1.15)
CENTIPEDE_MAX_DY = 0.45
CENTIPEDE_MAX_RESET_ATTEMPTS = 100


def fail(msg):
    sys.stderr.write("make_fixtures.py: ERROR: %s\n" % msg)
    sys.exit(1)


# --------------------------------------------------------------------------- library check


def mapped_mujoco_libraries():
    """Distinct files named like libmujoco mapped into this process."""
    paths = set()
    with open("/proc/self/maps") as f:
        for line in f:
            parts = line.split(None, 5)
            if len(parts) == 6 and "libmujoco" in os.path.basename(parts[5].strip()):
                paths.add(parts[5].strip())
    return sorted(paths)


def sha256_of(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def debian_package_of(path):
    try:
        owner = subprocess.run(["dpkg", "-S", path], capture_output=True, text=True, check=True)
        pkg = owner.stdout.split(":")[0].strip()
        ver = subprocess.run(
            ["dpkg-query", "-W", "-f=${Version}", pkg], capture_output=True, text=True, check=True
        ).stdout.strip()
        return "%s %s" % (pkg, ver)
    except (OSError, subprocess.CalledProcessError):
        return None


def check_library(expected, label):
    import mujoco  # noqa: F401  (loads libmujoco)

    libs = mapped_mujoco_libraries()
    want = os.path.realpath(expected)
    if len(libs) != 1 or os.path.realpath(libs[0]) != want:
        fail(
            "expected exactly one libmujoco mapped, %s; /proc/self/maps has %r "
            "(LD_PRELOAD=%r)" % (want, libs, os.environ.get("LD_PRELOAD"))
        )
    if mujoco.mj_version() != 222 or mujoco.__version__ != "2.2.2":
        fail("mujoco version is %s / %d, expected 2.2.2 / 222" % (mujoco.__version__, mujoco.mj_version()))
    digest = sha256_of(libs[0])
    desc = "%s (%s" % (expected, label)
    pkg = debian_package_of(want) if label.lower().startswith("debian") else None
    if pkg:
        desc += ", package %s" % pkg
    desc += ", sha256 %s)" % digest[:16]
    print("libmujoco mapped: %s -> %s" % (libs[0], desc))
    return desc


# --------------------------------------------------------------------------- helpers


def models_dir():
    d = os.environ.get("PARITY_MODELS_DIR")
    if not d:
        fail("set PARITY_MODELS_DIR to the folder of original models (docs/sources.md section 9)")
    return os.path.abspath(d)


def recorded_digests():
    """file name -> sha256 from tests/fixtures/originals/SHA256SUMS."""
    path = os.environ.get("PARITY_SHA256SUMS") or os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "..", "..", "tests", "fixtures", "originals", "SHA256SUMS"
    )
    digests = {}
    with open(path) as f:
        for line in f:
            parts = line.split()
            if len(parts) == 2:
                digests[parts[1].lstrip("*")] = parts[0]
    return digests


def check_original(path):
    """Refuses an original whose sha256 is not the one recorded in SHA256SUMS."""
    name = os.path.basename(path)
    want = recorded_digests().get(name)
    got = sha256_of(path)
    if want is None:
        fail("tests/fixtures/originals/SHA256SUMS has no digest for %s" % name)
    if got != want:
        fail("%s has sha256 %s, SHA256SUMS records %s (not the original the tests were made from)" % (path, got, want))
    return path


def floats(a):
    import numpy as np

    out = [float(x) for x in np.asarray(a, dtype=np.float64).ravel()]
    for x in out:
        if not math.isfinite(x):
            raise ValueError("non-finite value in fixture data")
    return out


def draw_actions(rng, ctrlrange, n_steps):
    lo, hi = ctrlrange[:, 0], ctrlrange[:, 1]
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    u = rng.uniform(-1.0, 1.0, size=(n_steps, ctrlrange.shape[0]))
    return centre + ACTION_SCALE * half * u


def dump_json(obj, level=0):
    """JSON with one key per line and one row per line for 2-D arrays; floats use
    repr (shortest string that round-trips to the same double)."""
    pad = "  " * level
    if isinstance(obj, dict):
        items = ['%s  %s: %s' % (pad, json.dumps(k), dump_json(v, level + 1)) for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, list):
        if obj and all(isinstance(x, dict) for x in obj):
            return "[\n" + ",\n".join(pad + "  " + dump_json(x, level + 1) for x in obj) + "\n" + pad + "]"
        if obj and all(isinstance(x, list) for x in obj):
            return "[\n" + ",\n".join(pad + "  " + dump_json(x, level + 1) for x in obj) + "\n" + pad + "]"
        return "[" + ",".join(dump_json(x, level + 1) for x in obj) + "]"
    if isinstance(obj, bool) or obj is None or isinstance(obj, (int, str)):
        return json.dumps(obj)
    if isinstance(obj, float):
        if not math.isfinite(obj):
            raise ValueError("non-finite float")
        return repr(obj)
    raise TypeError("cannot serialise %r" % type(obj))


def write_fixture(out_dir, name, doc):
    text = dump_json(doc) + "\n"
    if json.loads(text) != doc:
        fail("JSON round trip changed the data for %s" % name)
    path = os.path.join(out_dir, name + ".json")
    with open(path, "w") as f:
        f.write(text)
    print("wrote %s (%.2f MB)" % (path, len(text) / 1e6))
    if len(text) > 5e6:
        fail("%s is larger than 5 MB" % path)


# --------------------------------------------------------------------------- gym agents


def make_gym_env(env_id, xml_name, mdir):
    """gymnasium's v4 env, loaded from the ORIGINAL model file.

    v4 envs take no xml_file argument, so the asset name is mapped to the original
    file while the env is built; the original must also be byte-identical to the
    package's asset."""
    import gymnasium as gym
    from gymnasium.envs.mujoco import mujoco_env

    asset = os.path.join(os.path.dirname(mujoco_env.__file__), "assets", xml_name)
    original = os.path.join(mdir, xml_name)
    if not os.path.isfile(original):
        original = asset  # gymnasium's own file is the original
    check_original(original)
    with open(original, "rb") as f1, open(asset, "rb") as f2:
        if f1.read() != f2.read():
            fail("%s differs from gymnasium's asset %s" % (original, asset))
    real_expand = mujoco_env.expand_model_path

    def expand(path):
        return original if path == xml_name else real_expand(path)

    mujoco_env.expand_model_path = expand
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            env = gym.make(env_id).unwrapped
    finally:
        mujoco_env.expand_model_path = real_expand
    if env.fullpath != original:
        fail("%s loaded %s, not %s" % (env_id, env.fullpath, original))
    return env


def gym_initial_state(env, noise_kind, seed):
    import numpy as np

    rng = np.random.default_rng(seed)
    s = env._reset_noise_scale
    qpos = env.init_qpos + rng.uniform(low=-s, high=s, size=env.model.nq)
    if noise_kind == "uniform":
        qvel = env.init_qvel + rng.uniform(low=-s, high=s, size=env.model.nv)
    else:
        qvel = env.init_qvel + s * rng.standard_normal(env.model.nv)
    return qpos, qvel


def gym_fixture(name, lib_desc, mdir):
    import gymnasium as gym
    import mujoco
    import numpy as np

    env_id, xml_name, noise_kind = GYM_ENVS[name]
    probe = make_gym_env(env_id, xml_name, mdir)
    m = probe.model
    doc = {
        "env": name,
        "source": "gymnasium %s %s (env.unwrapped, original xml), mujoco python %s, numpy %s, libmujoco: %s"
        % (gym.__version__, env_id, mujoco.__version__, np.__version__, lib_desc),
        "model_original": xml_name,
        "frame_skip": int(probe.frame_skip),
        "dt": float(probe.dt),
        "nq": int(m.nq),
        "nv": int(m.nv),
        "nu": int(m.nu),
        "nbody": int(m.nbody),
        "obs_dim": int(probe.observation_space.shape[0]),
        "steps": N_STEPS,
        "reset_noise": (
            "qpos = init_qpos + U(-s, s), qvel = init_qvel + U(-s, s)"
            if noise_kind == "uniform"
            else "qpos = init_qpos + U(-s, s), qvel = init_qvel + s * N(0, 1)"
        )
        + ", s = %r, numpy default_rng(seed), qpos drawn first" % float(probe._reset_noise_scale),
        "actions_rule": "default_rng(seed + %d).uniform(-1, 1, (steps, nu)) * %r * half-range + centre of ctrlrange"
        % (ACTION_SEED_OFFSET, ACTION_SCALE),
        "initial_obs_convention": "gymnasium: set_state runs mj_forward only (cfrc_ext stays 0); checked: an "
        "extra mj_rnePostConstraint would not change initial_obs for these cases",
        "procedure": "fresh env per case; env.set_state(qpos, qvel) (mj_forward; cfrc_ext stays 0); "
        "initial_obs = env._get_obs(); then per action env.step(a): ctrl = a, mj_step x frame_skip, "
        "mj_rnePostConstraint; stepping continues after terminated",
        "actuator_ctrlrange": [floats(r) for r in m.actuator_ctrlrange],
        "cases": [],
    }
    probe.close()

    for seed in range(N_CASES):
        env = make_gym_env(env_id, xml_name, mdir)
        qpos, qvel = gym_initial_state(env, noise_kind, seed)

        env.set_state(qpos, qvel)  # note: mj_forward (2.2.2) normalises a free joint's quaternion in place
        initial_obs = env._get_obs()

        # cross-check: gymnasium's own reset_model with the same generator gives the same state
        check = make_gym_env(env_id, xml_name, mdir)
        check.np_random = np.random.default_rng(seed)
        mujoco.mj_resetData(check.model, check.data)
        check_obs = check.reset_model()
        if not (
            np.array_equal(check.data.qpos, env.data.qpos)
            and np.array_equal(check.data.qvel, env.data.qvel)
            and np.array_equal(check_obs, initial_obs)
        ):
            fail("%s seed %d: own reset noise differs from gymnasium's reset_model" % (name, seed))
        # had mj_rnePostConstraint been called after mj_forward, only cfrc_ext could change (it
        # is in humanoid's obs): make sure the reset convention cannot matter for these starts
        mujoco.mj_rnePostConstraint(check.model, check.data)
        if not np.array_equal(check._get_obs(), initial_obs):
            fail("%s seed %d: initial_obs would depend on calling mj_rnePostConstraint at reset" % (name, seed))
        check.close()
        actions = draw_actions(np.random.default_rng(ACTION_SEED_OFFSET + seed), m.actuator_ctrlrange, N_STEPS)
        case = {
            "seed": seed,
            "action_seed": ACTION_SEED_OFFSET + seed,
            "qpos": floats(qpos),
            "qvel": floats(qvel),
            "initial_obs": floats(initial_obs),
            "actions": [floats(a) for a in actions],
            "obs": [],
            "rewards": [],
            "terminated": [],
            "x_velocity": [],
        }
        if name == "humanoid":
            case["contact_cost"] = []
            case["contact_cost_clipped"] = []
        for a in actions:
            obs, reward, terminated, _truncated, info = env.step(a)
            case["obs"].append(floats(obs))
            case["rewards"].append(float(reward))
            case["terminated"].append(bool(terminated))
            case["x_velocity"].append(float(info["x_velocity"]))
            if name == "humanoid":
                cc = 5e-7 * float(np.sum(np.square(env.data.cfrc_ext)))
                case["contact_cost"].append(cc)
                case["contact_cost_clipped"].append(min(cc, 10.0))
        case["final_qpos"] = floats(env.data.qpos)
        case["final_qvel"] = floats(env.data.qvel)
        first = case["terminated"].index(True) if True in case["terminated"] else None
        print("  %s seed %d: first terminated step %s, return %.3f" % (name, seed, first, sum(case["rewards"])))
        doc["cases"].append(case)
        env.close()
    return doc


# --------------------------------------------------------------------------- centipedes


class Centipede:
    """docs/sources.md §3's CentipedeN-v1 step on the raw bindings."""

    def __init__(self, xml_path, n_legs):
        import mujoco

        self.mj = mujoco
        self.model = mujoco.MjModel.from_xml_path(xml_path)
        self.data = mujoco.MjData(self.model)
        self.n_legs = n_legs
        self.n_torso = int(math.ceil(n_legs / 2.0))
        self.frame_skip = CENTIPEDE_FRAME_SKIP
        self.dt = self.model.opt.timestep * self.frame_skip
        self.ctrl_weight = 0.5 * 4.0 / n_legs
        self.contact_weight = 0.5e-3 * 4.0 / n_legs
        body = mujoco.mjtObj.mjOBJ_BODY
        geom = mujoco.mjtObj.mjOBJ_GEOM
        self.track_body_name = "torso_%d" % (self.n_torso - 1)
        self.track_body = mujoco.mj_name2id(self.model, body, self.track_body_name)
        self.torso_geoms = [mujoco.mj_name2id(self.model, geom, "torsoGeom_%d" % i) for i in range(self.n_torso)]
        if self.track_body < 0 or min(self.torso_geoms) < 0:
            fail("%s: torso bodies/geoms not found" % xml_path)
        jnt = mujoco.mjtObj.mjOBJ_JOINT
        names = [mujoco.mj_id2name(self.model, jnt, j) for j in range(self.model.njnt)]
        self.ankle_qpos = [int(self.model.jnt_qposadr[j]) for j, n in enumerate(names) if n.startswith("ankle_")]
        if len(self.ankle_qpos) != n_legs:
            fail("%s: found %d ankles, expected %d" % (xml_path, len(self.ankle_qpos), n_legs))
        if self.model.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE:
            fail("%s: first joint is not the free root" % xml_path)

    def init_qpos(self):
        q = self.model.qpos0.copy()
        q[self.ankle_qpos] = math.radians(CENTIPEDE_ANKLE_INIT_DEG)
        return q

    def set_state(self, qpos, qvel):
        """Returns the observation before mj_rnePostConstraint (cfrc_ext block 0)."""
        mj = self.mj
        mj.mj_resetData(self.model, self.data)
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        mj.mj_forward(self.model, self.data)
        forward_only = self.obs()
        mj.mj_rnePostConstraint(self.model, self.data)
        return forward_only

    def healthy(self):
        import numpy as np

        d = self.data
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            return False
        z = d.geom_xpos[self.torso_geoms, 2]
        lo, hi = CENTIPEDE_HEIGHT_RANGE
        if not np.all((z > lo) & (z < hi)):
            return False
        y = d.geom_xpos[self.torso_geoms, 1]
        return bool(np.all(np.abs(y[:-1] - y[1:]) < CENTIPEDE_MAX_DY))

    def obs(self):
        import numpy as np

        d = self.data
        return np.concatenate([d.qpos[2:], d.qvel, np.clip(d.cfrc_ext, -1.0, 1.0).ravel()])

    def step(self, a):
        import numpy as np

        mj, m, d = self.mj, self.model, self.data
        x_before = float(d.xpos[self.track_body, 0])
        d.ctrl[:] = a
        for _ in range(self.frame_skip):
            mj.mj_step(m, d)
        mj.mj_rnePostConstraint(m, d)
        x_after = float(d.xpos[self.track_body, 0])
        forward = (x_after - x_before) / self.dt
        ctrl_cost = self.ctrl_weight * float(np.sum(np.square(a)))
        contact_cost = self.contact_weight * float(np.sum(np.square(np.clip(d.cfrc_ext, -1.0, 1.0))))
        reward = forward - ctrl_cost - contact_cost + 1.0
        return self.obs(), reward, not self.healthy(), forward, ctrl_cost, contact_cost


def centipede_fixture(name, lib_desc, mdir):
    import mujoco
    import numpy as np

    xml_name, n_legs = CENTIPEDES[name]
    xml_path = check_original(os.path.join(mdir, xml_name))
    probe = Centipede(xml_path, n_legs)
    m = probe.model
    doc = {
        "env": name,
        "source": "own implementation of docs/sources.md section 3 (NerveNet Centipede%s-v1 step), "
        "mujoco python %s, numpy %s, libmujoco: %s"
        % (xml_name[len("Centipede"):-len(".xml")], mujoco.__version__, np.__version__, lib_desc),
        "model_original": xml_name,
        "frame_skip": probe.frame_skip,
        "dt": float(probe.dt),
        "nq": int(m.nq),
        "nv": int(m.nv),
        "nu": int(m.nu),
        "nbody": int(m.nbody),
        "obs_dim": int(probe.obs().shape[0]),
        "steps": N_STEPS,
        "n_legs": n_legs,
        "track_body": probe.track_body_name,
        "ankle_init_deg": CENTIPEDE_ANKLE_INIT_DEG,
        "reset_noise": "init_qpos = qpos0 with every ankle_* joint at %r deg; qpos = init_qpos + U(-%r, %r) "
        "(numpy default_rng(seed), drawn first), root quaternion qpos[3:7] then normalised; "
        "qvel = %r * N(0, 1); redrawn from the same generator until healthy (reset_attempts)"
        % (CENTIPEDE_ANKLE_INIT_DEG, CENTIPEDE_QPOS_NOISE, CENTIPEDE_QPOS_NOISE, CENTIPEDE_QVEL_NOISE),
        "actions_rule": "default_rng(seed + %d).uniform(-1, 1, (steps, nu)) * %r * half-range + centre of ctrlrange"
        % (ACTION_SEED_OFFSET, ACTION_SCALE),
        "initial_obs_convention": "initial_obs is taken after mj_forward AND mj_rnePostConstraint, so its cfrc_ext "
        "block holds the initial contact forces (initial_ncon > 0 in some cases); initial_obs_forward_only is the "
        "gymnasium-style observation after mj_forward alone (cfrc_ext block 0)",
        "procedure": "mj_resetData; qpos, qvel set; mj_forward; mj_rnePostConstraint; initial_obs. Per action: "
        "x_before = xpos[track_body].x; ctrl = a; mj_step x 5; mj_rnePostConstraint; x_after = xpos[track_body].x; "
        "reward = forward - ctrl_cost - contact_cost + 1 with forward = (x_after - x_before) / dt, "
        "ctrl_cost = 0.5*(4/N)*sum(a^2), contact_cost = 0.5e-3*(4/N)*sum(clip(cfrc_ext,-1,1)^2); "
        "terminated = not (finite qpos,qvel and every torsoGeom z in (0.35, 1.15) and every "
        "|y_i - y_(i+1)| < 0.45 of consecutive torsoGeom geom_xpos); stepping continues after terminated",
        "actuator_ctrlrange": [floats(r) for r in m.actuator_ctrlrange],
        "cases": [],
    }

    for seed in range(N_CASES):
        env = Centipede(xml_path, n_legs)
        rng = np.random.default_rng(seed)
        init = env.init_qpos()
        for attempt in range(1, CENTIPEDE_MAX_RESET_ATTEMPTS + 1):
            qpos = init + rng.uniform(-CENTIPEDE_QPOS_NOISE, CENTIPEDE_QPOS_NOISE, size=m.nq)
            qpos[3:7] /= np.linalg.norm(qpos[3:7])
            qvel = CENTIPEDE_QVEL_NOISE * rng.standard_normal(m.nv)
            initial_obs_forward_only = env.set_state(qpos, qvel)
            if env.healthy():
                break
        else:
            fail("%s seed %d: no healthy initial state in %d draws" % (name, seed, CENTIPEDE_MAX_RESET_ATTEMPTS))
        if env.data.ncon != 0:
            print("  note: %s seed %d starts with %d contacts" % (name, seed, env.data.ncon))
        initial_obs = env.obs()
        actions = draw_actions(np.random.default_rng(ACTION_SEED_OFFSET + seed), m.actuator_ctrlrange, N_STEPS)
        case = {
            "seed": seed,
            "action_seed": ACTION_SEED_OFFSET + seed,
            "reset_attempts": attempt,
            "initial_ncon": int(env.data.ncon),
            "qpos": floats(qpos),
            "qvel": floats(qvel),
            "initial_obs": floats(initial_obs),
            "initial_obs_forward_only": floats(initial_obs_forward_only),
            "actions": [floats(a) for a in actions],
            "obs": [],
            "rewards": [],
            "terminated": [],
            "forward": [],
            "ctrl_cost": [],
            "contact_cost": [],
        }
        for a in actions:
            obs, reward, terminated, forward, ctrl_cost, contact_cost = env.step(a)
            case["obs"].append(floats(obs))
            case["rewards"].append(float(reward))
            case["terminated"].append(bool(terminated))
            case["forward"].append(forward)
            case["ctrl_cost"].append(ctrl_cost)
            case["contact_cost"].append(contact_cost)
        case["final_qpos"] = floats(env.data.qpos)
        case["final_qvel"] = floats(env.data.qvel)
        first = case["terminated"].index(True) if True in case["terminated"] else None
        print(
            "  %s seed %d: %d reset draw(s), first terminated step %s, return %.3f"
            % (name, seed, attempt, first, sum(case["rewards"]))
        )
        doc["cases"].append(case)
    return doc


# --------------------------------------------------------------------------- compare


def compare(dir_a, dir_b):
    """Largest differences between two fixture sets made from the same cases."""
    print("| env | case | max abs diff obs | max abs diff reward | max abs diff final qpos/qvel | "
          "first step with obs diff > 1e-6 | terminated flags differ |")
    print("|---|---|---|---|---|---|---|")
    worst = 0.0
    for name in list(GYM_ENVS) + list(CENTIPEDES):
        with open(os.path.join(dir_a, name + ".json")) as f:
            a = json.load(f)
        with open(os.path.join(dir_b, name + ".json")) as f:
            b = json.load(f)
        for ca, cb in zip(a["cases"], b["cases"]):
            if ca["qpos"] != cb["qpos"] or ca["actions"] != cb["actions"]:
                fail("%s case %d: inputs differ" % (name, ca["seed"]))
            per_step = [max(abs(x - y) for x, y in zip(oa, ob)) for oa, ob in zip(ca["obs"], cb["obs"])]
            d_obs = max(per_step)
            d_rew = max(abs(x - y) for x, y in zip(ca["rewards"], cb["rewards"]))
            d_fin = max(abs(x - y) for x, y in zip(ca["final_qpos"] + ca["final_qvel"], cb["final_qpos"] + cb["final_qvel"]))
            first = next((i for i, d in enumerate(per_step) if d > 1e-6), None)
            flags = sum(x != y for x, y in zip(ca["terminated"], cb["terminated"]))
            worst = max(worst, d_obs)
            print("| %s | %d | %.3g | %.3g | %.3g | %s | %d |" % (name, ca["seed"], d_obs, d_rew, d_fin,
                                                                "-" if first is None else first, flags))
    print("largest obs difference overall: %.3g" % worst)


# --------------------------------------------------------------------------- main


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", help="output directory for <env>.json")
    ap.add_argument("--expect-lib", help="the libmujoco file that must be mapped into this process")
    ap.add_argument("--lib-label", default="Debian", help="how to describe that library in 'source'")
    ap.add_argument("--only", nargs="*", help="subset of env names")
    ap.add_argument("--compare", nargs=2, metavar=("DIR_A", "DIR_B"))
    args = ap.parse_args()

    if args.compare:
        compare(*args.compare)
        return
    if not args.out or not args.expect_lib:
        ap.error("--out and --expect-lib are required")
    lib_desc = check_library(args.expect_lib, args.lib_label)
    mdir = models_dir()
    os.makedirs(args.out, exist_ok=True)
    names = args.only or (list(GYM_ENVS) + list(CENTIPEDES))
    for name in names:
        if name in GYM_ENVS:
            doc = gym_fixture(name, lib_desc, mdir)
        elif name in CENTIPEDES:
            doc = centipede_fixture(name, lib_desc, mdir)
        else:
            fail("unknown env %r" % name)
        write_fixture(args.out, name, doc)
    # the library must still be the only one after everything ran
    check_library(args.expect_lib, args.lib_label)


if __name__ == "__main__":
    main()
