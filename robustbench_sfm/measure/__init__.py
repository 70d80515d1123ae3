"""Measuring: what turns a model, samples and a perturbation into numbers.

    contract.py        the adapter's outputs checked on the first batch, before any job
    inputs.py          samples at the model's size, corrupted images, attack noise (+ stored trees)
    scene_depth.py     the depth-aware corruptions' depth: GT (nearest-fill) or a reference model's
    pipeline.py        a pass's inputs prepared ahead of the model by worker threads
    passes.py          a pass: several cards' measurements on one walk over the data
    measurement.py     what a pass measured for one card (Measurement): the card's outcome fields
    depth_scoring.py   depth prediction and per-image scoring by a protocol
    attack_losses.py   what each attack climbs (pgd: clean comparison frames; pgd_gt; flips)
    worst_case.py      the per-image worst-case ensemble (APGD, PGD, a square search)
    attack_effects.py  effect checks of attack cards: what the attack did to the prediction
    trajectory.py      pose under a perturbation: chained pairs, t_err / r_err / ATE
    efficiency.py      the efficiency card: params, MACs, fps, memory, J/frame
    energy.py          RAPL / NVML meters or null with a reason

Nothing here writes files or knows about jobs (harness/) or reports (reporting/).
"""
