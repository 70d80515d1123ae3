"""AutoAttack's APGD (fra31/auto-attack, `autopgd_base.py`, `attack_single_run`, L-inf) written out the way its
loop reads, independently of attacks/apgd.py: the reference `tests/core/test_apgd.py` checks rbsfm's APGD against
step for step, and `benchmarks/bench_worst_case.py --check-autoattack` runs the worst case against (100
iterations from AutoAttack's random start, on the protocol's RMSE)."""
import torch


def reference_start(x, eps, generator):
    """AutoAttack's L-inf start: t ~ U(-1, 1), scaled so each sample's largest |t| is 1; x + eps t, clipped."""
    t = 2 * torch.rand(x.shape, generator=generator, dtype=x.dtype) - 1
    return (x + eps / 255.0 * t / t.reshape(x.shape[0], -1).abs().max(dim=1)[0].view(-1, 1, 1, 1)).clamp(0.0, 1.0)


def reference_apgd(x, loss_fn, eps, n_iter, x_start):
    """APGD written out the way AutoAttack's attack_single_run loop reads (counters, k, the
    oscillation count over loss_steps), independently of attacks/apgd.py; one run, L-inf."""
    r = eps / 255.0
    n_iter_2, n_iter_min, size_decr = max(int(0.22 * n_iter), 1), max(int(0.06 * n_iter), 1), max(int(0.03 * n_iter), 1)

    def clip(z):
        return torch.clamp(torch.min(torch.max(z, x - r), x + r), 0.0, 1.0)

    def grad_of(z):
        z = z.clone().requires_grad_(True)
        loss = loss_fn(z)
        (g,) = torch.autograd.grad(loss.sum(), z)
        return loss.detach(), g

    x_adv = x_start.clone()
    loss, grad = grad_of(x_adv)
    start_loss = loss.clone()
    x_best, grad_best, loss_best = x_adv.clone(), grad.clone(), loss.clone()
    loss_steps = torch.zeros(n_iter, x.shape[0])
    step = 2 * r * torch.ones(x.shape[0], 1, 1, 1)
    x_adv_old = x_adv.clone()
    k, counter3 = n_iter_2, 0
    loss_best_last_check, reduced_last_check = loss_best.clone(), torch.ones(x.shape[0])
    halvings = []
    for i in range(n_iter):
        grad2 = x_adv - x_adv_old
        x_adv_old = x_adv.clone()
        a = 0.75 if i > 0 else 1.0
        x1 = clip(x_adv + step * torch.sign(grad))
        x_adv = clip(x_adv + (x1 - x_adv) * a + grad2 * (1 - a))
        loss, grad = grad_of(x_adv)
        loss_steps[i] = loss
        better = loss > loss_best
        x_best[better], grad_best[better], loss_best[better] = x_adv[better], grad[better], loss[better]
        counter3 += 1
        if counter3 == k:
            t = torch.zeros(x.shape[0])
            for c in range(k):  # the first iterate is compared with the start (AutoAttack: an unset row)
                before = loss_steps[i - c - 1] if i - c - 1 >= 0 else start_loss
                t += (loss_steps[i - c] > before).float()
            osc = t <= k * 0.75
            no_impr = (reduced_last_check == 0) & (loss_best_last_check >= loss_best)
            h = osc | no_impr
            reduced_last_check, loss_best_last_check = h.float(), loss_best.clone()
            step[h] /= 2.0
            x_adv[h], grad[h] = x_best[h].clone(), grad_best[h].clone()
            halvings.append((i + 1, h.tolist()))
            k = max(k - size_decr, n_iter_min)
            counter3 = 0
    return x_best, loss_best, halvings
