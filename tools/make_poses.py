#!/usr/bin/python3
"""make_poses.py — writes the poses e3g-export ships in configs/poses/ (run from the repository
root: /usr/bin/python3 tools/make_poses.py). Needs numpy; the files are committed, so neither
the build nor the tests run this.

SMPL-X axes (the synthetic body and the official model alike): y up, the body faces +z, its left
arm along +x in the zero pose (a T-pose). Joint rotations are axis-angle in the parent's rest
frame, body_pose index = joint index - 1 (1 left hip, 2 right hip, 4/5 knees, 16/17 shoulders,
18/19 elbows, 20/21 wrists). Writes
  tpose.json       the zero pose (arms horizontal), hands relaxed (the model's hand mean)
  apose.json       arms lowered 45 degrees
  walk.json        one frame of a walk: left leg forward, right leg back with the knee bent,
                   arms down swinging opposite the legs, elbows slightly bent
  wave.json        right arm raised with the forearm up, flat hand with spread fingers
                   (flat_hand_mean), left arm down
  open_mouth.json  the T-pose with the jaw opened 0.45 rad
  walk_cycle.npz   an AMASS-style SMPL-X motion (poses (N,165), trans (N,3), betas (16,),
                   mocap_frame_rate 30): one walking cycle of 1.2 s (36 frames) moving forward
                   (+z) at 1.1 m/s, built from the same joint angles as walk.json
novel.json (the train stage's novel pose) is not written here."""
import json
import math
import os

import numpy as np

OUT = "configs/poses"


def rodrigues(r):
    r = np.asarray(r, dtype=np.float64)
    t = np.linalg.norm(r)
    if t < 1e-12:
        return np.eye(3)
    k = r / t
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * K @ K


def axis_angle(R):
    """The axis-angle of a rotation matrix (angle below pi)."""
    c = max(-1.0, min(1.0, (np.trace(R) - 1) / 2))
    t = math.acos(c)
    if t < 1e-12:
        return np.zeros(3)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2 * math.sin(t))
    return w * t


def rot(axis, angle):
    r = np.zeros(3)
    r["xyz".index(axis)] = angle
    return r


def then(first, second):
    """The axis-angle of `first` followed by `second` (both in the same frame)."""
    return axis_angle(rodrigues(second) @ rodrigues(first))


def body(**joints):
    """body_pose (63) from {joint index: axis-angle}."""
    b = np.zeros(63)
    for j, r in joints.items():
        i = int(j[1:])
        b[3 * (i - 1):3 * i] = r
    return b


def walk_angles(phase):
    """Body pose of a walk at phase in [0, 2 pi): 0 = left leg forward."""
    s = math.sin(phase)
    swing = 0.45 * math.cos(phase)           # + : left leg forward
    lknee = 0.1 + 0.55 * max(0.0, -math.cos(phase - 0.6))
    rknee = 0.1 + 0.55 * max(0.0, math.cos(phase - 0.6))
    arm = 0.35 * math.cos(phase)             # + : right arm forward
    down = 1.2                               # arms lowered from the T-pose
    return body(
        j1=rot("x", -swing), j2=rot("x", swing),
        j4=rot("x", lknee), j5=rot("x", rknee),
        j3=rot("y", 0.08 * s),
        j16=then(rot("z", -down), rot("x", arm)),     # left arm: down, then swung
        j17=then(rot("z", down), rot("x", -arm)),     # right arm
        j18=rot("y", -0.35), j19=rot("y", 0.35))


def write_json(name, d):
    """One key per line, as novel.json."""
    rows = []
    for k, v in d.items():
        if isinstance(v, np.ndarray):
            v = [round(float(x), 6) + 0.0 for x in v]   # + 0.0: no "-0.0"
        rows.append(" %s: %s" % (json.dumps(k), json.dumps(v)))
    with open(os.path.join(OUT, name), "w", encoding="utf-8") as f:
        f.write("{\n" + ",\n".join(rows) + "\n}\n")


def main():
    write_json("tpose.json", {"body_pose": np.zeros(63)})
    write_json("apose.json", {"body_pose": body(j16=rot("z", -0.785398), j17=rot("z", 0.785398))})
    write_json("walk.json", {"body_pose": walk_angles(0.0)})
    # Spread fingers: the first joint of index, middle, ring and pinky turned in the palm plane
    # (about y for a palm-down hand), away from the middle finger; the thumb opened.
    # Hand joint order: index 1-3, middle 1-3, pinky 1-3, ring 1-3, thumb 1-3.
    spread = {0: 0.3, 3: 0.05, 6: -0.45, 9: -0.2}
    right = np.zeros(45)
    for j, a in spread.items():
        right[3 * j:3 * j + 3] = rot("y", a)
    right[36:39] = rot("y", 0.5)
    left = np.zeros(45)
    for j, a in spread.items():
        left[3 * j:3 * j + 3] = rot("y", -a)
    left[36:39] = rot("y", -0.5)
    write_json("wave.json", {
        "body_pose": body(j16=rot("z", -1.2), j17=rot("z", -0.35), j19=rot("z", -1.35),
                          j21=rot("x", -0.2), j18=rot("y", -0.2)),
        "left_hand_pose": left, "right_hand_pose": right, "flat_hand_mean": True})
    write_json("open_mouth.json", {"body_pose": np.zeros(63), "jaw_pose": rot("x", 0.45)})

    fps, frames, speed = 30.0, 36, 1.1
    poses = np.zeros((frames, 165))
    trans = np.zeros((frames, 3))
    for f in range(frames):
        phase = 2 * math.pi * f / frames
        poses[f, 3:66] = walk_angles(phase)
        trans[f] = [0.0, 0.015 * math.cos(2 * phase), speed * f / fps]
    np.savez_compressed(os.path.join(OUT, "walk_cycle.npz"), poses=poses, trans=trans,
                        betas=np.zeros(16), mocap_frame_rate=np.array(fps))


if __name__ == "__main__":
    main()
