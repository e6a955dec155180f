"""Fingerprints of offline specs: what decides the numbers of a stored row.

A row of the result store is one (task, method). Its numbers depend on the spec's *setting*
(world, observations, seeds, collection, regions, dataset, metrics) and on the method's
canonical label, never on which other methods, N values or runs the spec lists. So the store
keys rows by the **setting fingerprint** (``setting_fingerprint``) and the row's method label,
and a spec can grow by methods, N values and runs while its stored rows stay valid.

Stores written before (manifest schema 1) hold the **legacy fingerprint**, the setting plus
the spec's list of methods (``legacy_fingerprint``); it is still computed, for given methods,
to recognise them. Both are kept stable for shipped specs: many branches below leave a key out
when it has the value every store had before the key existed.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict


def digest(content: dict) -> str:
    """The first 16 hex digits of the SHA-256 of ``content`` as sorted JSON."""
    blob = json.dumps(content, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def setting_content(spec) -> dict:
    """Everything of an offline spec that decides a row's numbers, but its methods."""
    from .userdata import user_data

    content = asdict(spec)
    for key in ("runs", "ns", "obs_dims", "description", "source", "name", "methods"):
        content.pop(key)
    world = spec.world()
    content["world"] = world.fingerprint
    content["layout"] = None
    # the numbers in effect (the world's fingerprint holds them too): stores written before
    # these keys became optional keep their fingerprints
    content.pop("world_file")
    for key in ("compare_with", "variant"):
        content.pop(key)
    spec.classes_in_effect(content, world, bool(spec.dataset))
    if spec.dataset:  # what the files hold, not where they are
        content["dataset"] = user_data(spec.dataset)[2]
    else:
        content.pop("dataset")
    content["gamma"] = world.gamma
    if hasattr(world, "fail_slippery"):  # a grid's (a tabular MDP's numbers are its tables)
        content["fail_slippery"] = world.fail_slippery
        content["fail_normal"] = world.fail_normal
    else:
        del content["fail_slippery"], content["fail_normal"]
    if content["collect"] == "uniform":  # the paper's collection: fingerprints as before
        del content["collect"], content["collect_epsilon"]
    if not spec.regions:  # one region per state, as before the key: fingerprints stay
        del content["regions"]
    if spec.ties == "first":  # the tie rule of every store before the key
        del content["ties"]
    # before the key, a user's dataset with a reward column was planned on its estimate:
    # such specs change fingerprint (their rows meant another thing), the others keep theirs
    if spec.rewards == "world" and not (
        spec.dataset and user_data(spec.dataset)[0].rewards is not None
    ):
        del content["rewards"]
    return content


def setting_fingerprint(content: dict) -> str:
    """The fingerprint of a setting (``setting_content``): manifest schema 2 and its rows."""
    return digest(content)


def legacy_fingerprint(content: dict, methods) -> str:
    """The fingerprint of a setting with a list of methods (canonical labels, in the order the
    spec listed them): what manifest schema 1 and the rows of its stores hold."""
    return digest({**content, "methods": list(methods)})
