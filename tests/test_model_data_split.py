"""Model / data split: an ArmModel holds no pin.Data; each thread evaluates in its own."""
from __future__ import annotations

import threading

import numpy as np
import pinocchio as pin

from manipcal.arm.model import ArmModel, _thread_workspace
from manipcal.effects import Compliance, ErrorFrames, PoseSet
from manipcal.arm.robot import load_robot


def _model_and_poses():
    robot = load_robot("iiwa7")
    rng = np.random.default_rng(5)
    q = rng.uniform(robot.lower * 0.9, robot.upper * 0.9, (3, robot.n_joints))
    comps = tuple((j, c) for j in range(1, robot.n_joints + 1) for c in range(6))
    poses = PoseSet(q=q, station=np.zeros(3, dtype=int))
    model = ArmModel(robot, ("A",), (ErrorFrames(comps), Compliance(2).prepare(robot, poses)))
    return model, poses, rng


def test_threads_evaluate_in_their_own_data():
    model, poses, rng = _model_and_poses()
    P = len(model.space())
    xs = [1e-3 * rng.standard_normal(P) for _ in range(8)]
    serial = [model.evaluate(x, poses, jacobian=False)[0] for x in xs]
    out, datas = [None] * len(xs), []

    def work(k):
        for _ in range(20):                      # interleave the threads' forward kinematics
            out[k] = model.evaluate(xs[k], poses, jacobian=False)[0]
        # the objects themselves, not their ids: a finished thread's freed Data could lend its
        # id to the next thread's and make distinct Data look shared
        datas.append([v[1] for v in _thread_workspace(model, "kinematics").values()])

    threads = [threading.Thread(target=work, args=(k,)) for k in range(len(xs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for a, b in zip(out, serial):
        np.testing.assert_array_equal(a, b)      # same arithmetic: bit for bit
    ids = {id(d) for ds in datas for d in ds}    # all still alive here: ids are unique
    assert len(ids) == len(xs)                   # one pin.Data per thread, none shared
    # and the model itself carries none
    assert not any(isinstance(v, pin.Data) for v in vars(model).values())
    assert not any(isinstance(v, dict) and any(isinstance(w, tuple) and any(
        isinstance(u, pin.Data) for u in w) for w in v.values()) for v in vars(model).values())
