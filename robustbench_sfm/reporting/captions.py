"""What each table is, in words, and the note of a label-free section: the headings leaderboard.md and the
page share (report.py, page.py), in one place."""
from __future__ import annotations

LABEL_FREE_NOTE = ("Label-free: every number here is measured against each model's own clean prediction of the "
                   "same image, not against ground truth (`--reference clean-prediction`, docs/PROTOCOLS.md §13): "
                   "stability RMSE / abs rel are how far the perturbed depth moved from the clean depth (RMSE in "
                   "units of the image's median depth under median scaling), pose the drift of the perturbed "
                   "trajectory from the clean one. Never ranked with the ground-truth sections.")

#: what each table is, in words: its heading in leaderboard.md and on the page (the code name is its anchor)
TABLE_CAPTIONS = {
    "leaderboard": "Leaderboard", "table9": "Robustness aggregates (the paper's Table 9)",
    "corruptions": "The 15 natural corruptions at severity 5", "worst_case": "Attacks by strength: PGD, APGD and "
    "the worst case per image", "pgd": "The paper's PGD (appearance loss) by eps", "pgd_gt": "PGD on the error "
    "to ground truth (label-based) by eps", "flip": "Flip attacks (depth pushed towards its mirror image)",
    "kitti_c": "RoboDepth's KITTI-C scores", "drop": "Robustness drop: each corruption minus clean",
    "severities": "Error by corruption severity", "corruptions_3d": "Depth-aware corruptions beside their 2D "
    "counterparts", "worst_case_gaps": "How much further the stronger attacks reach", "validity": "Validity: "
    "models with known answers against their untrained twin", "paper_claims": "The paper's claims, checked on "
    "these cards", "pose": "Pose error (t_err) under each corruption", "kitti_c_dee1": "RoboDepth's corruption "
    "error on DEE1", "kitti_c_dee3": "RoboDepth's corruption error on DEE3", "kitti_c_published": "RoboDepth's "
    "published KITTI-C table (reported, not reproduced)",
    "uap": "Universal perturbations on held-out images", "uap_learning": "Universal perturbations: the learning "
    "split and the depth's scale", "patch": "Adversarial patches in image space, against a mid-grey patch",
    "patch3d": "Adversarial textures printed in the scene, against a mid-grey texture",
    "patch3d_distance": "Textures printed in the scene, by distance",
    "transfer": "Transfer: learned perturbations across models",
}


def caption(name: str) -> str:
    """A table's heading in words (an unknown table: its name)."""
    return TABLE_CAPTIONS.get(name, name.replace("_", " "))
