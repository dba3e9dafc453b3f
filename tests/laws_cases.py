"""Cases for the laws tests (tests/test_calibrate_laws.py): effects outside the catalogue
(hil.analysis.synthetic's Outside effects), the session made from them, the problem the
calibration would hand to hil.analysis.laws (the nominal replay, the channels beyond their
tolerance on the held-out part)."""

from __future__ import annotations

import numpy as np

from hil.analysis import fit as ft
from hil.analysis import laws
from hil.analysis import synthetic as sy
from hil.profiles import load_profile
from hil.io.sessions import load_session
from tests import calib_cases as cc

FORKLIFT_OUTSIDE = [
    ("cable", sy.CableLoss(R=0.15)),
    ("interspace", sy.SealInterspace(a_s=6e-6)),
    ("reel", sy.HoseReel(k=4000.0)),
    ("nonlin", sy.TransducerNonlinearity("x_fork", a=0.01)),
    ("warming", sy.WindingWarming(dR=0.12, tau=5.5)),
]


def session(rig, tmp_path, cid, outside, seed=11, fs=500.0, commands=None):
    pp = cc.profile_without(rig, None, tmp_path)
    prof = load_profile(pp)
    if commands is None:
        commands = cc.forklift_commands() if rig == "forklift" else cc.wheel_loader_commands(fs)
    path = tmp_path / f"{cid}.csv"
    sy.generate(prof, commands, fs, path, outside=outside, seed=seed)
    return prof, load_session(path, prof), pp, path


def propose_on(rig, tmp_path, cid, outside, **kw):
    prof, sess, pp, path = session(rig, tmp_path, cid, outside, **kw)
    prob = ft.Problem(prof, sess)
    Y0 = prob.simulate({})
    sys0 = np.array([ft.sys_rms(prob.raw_residual(Y0, prob.val_rows)[:, j], prob.specs[j].noise)
                     for j in range(len(prob.channels))])
    beyond = [c for j, c in enumerate(prob.channels) if sys0[j] > prob.tol[j]]
    val = ft.robust_cost(prob.residual(Y0, prob.val_rows))
    prop = laws.propose(prob, {}, Y0, beyond, val, progress=print)
    return prop, prob, beyond
