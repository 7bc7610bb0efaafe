"""The Adam baseline for the tansig/purelin MLP: minibatch Adam on the MSE in float32 with torch, an
optional dependency (``pip install 'ikpipe[adam]'``). The network layout is :mod:`.train_lm`'s; the
result is its :class:`~.train_lm.LMResult`."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from ..errors import IkpipeError
from .train_lm import LMResult, pack, sse_of


@dataclass
class AdamOptions:
    epochs: int = 1000
    lr: float = 1e-3
    batch_size: int = 256
    max_fail: int = 50
    max_time: float = math.inf
    goal: float = 0.0
    clock: Callable[[], float] = time.perf_counter   # for max_time and the "time" metric


def train_adam(weights, biases, x, t, opts: AdamOptions, *, val=None, seed: int = 0, callback=None,
               on_best=None) -> LMResult:
    """Minibatch Adam on the MSE in float32 (torch); same stops as LM where they apply.

    ``max_fail`` counts epochs without a new best validation MSE (patience); the
    best-validation parameters are returned; ``on_best(epoch, θ)`` sees each of them.
    """
    try:
        import torch
    except ImportError:
        raise IkpipeError("the MLP's trainer adam needs torch, an optional dependency: install its CPU build "
                          "(pip install torch==2.13.0, or pip install 'ikpipe[adam]'), "
                          "or use trainer lm or br") from None
    torch.manual_seed(seed)
    params = [torch.tensor(a, dtype=torch.float32, requires_grad=True) for wb in zip(weights, biases) for a in wb]
    xt, tt = torch.tensor(x, dtype=torch.float32), torch.tensor(t, dtype=torch.float32)
    xv, tv = (None, None) if val is None else (torch.tensor(val[0], dtype=torch.float32),
                                               torch.tensor(val[1], dtype=torch.float32))
    optim = torch.optim.Adam(params, lr=opts.lr)
    gen = torch.Generator().manual_seed(seed)

    def net(inp):
        h = inp
        for i in range(0, len(params) - 2, 2):
            h = torch.tanh(h @ params[i].T + params[i + 1])
        return h @ params[-2].T + params[-1]

    def snapshot():
        return [p.detach().double().numpy().copy() for p in params]

    start = opts.clock()
    best = (math.inf, snapshot(), 0)
    fails, epoch, reason, history = 0, 0, "epochs", []
    while epoch < opts.epochs:
        if opts.clock() - start >= opts.max_time:
            reason = "max_time"
            break
        for idx in torch.randperm(len(xt), generator=gen).split(opts.batch_size):
            optim.zero_grad()
            loss = torch.mean((net(xt[idx]) - tt[idx]) ** 2)
            loss.backward()
            optim.step()
        epoch += 1
        with torch.no_grad():
            mse = float(torch.mean((net(xt) - tt) ** 2))
            metrics = {"epoch": epoch, "train_mse": mse, "time": opts.clock() - start}
            score = mse
            if xv is not None:
                score = metrics["val_mse"] = float(torch.mean((net(xv) - tv) ** 2))
        if score < best[0]:
            best, fails = (score, snapshot(), epoch), 0
            if on_best:
                flat = best[1]
                on_best(epoch, pack(flat[0::2], flat[1::2]))
        else:
            fails += 1
        history.append(metrics)
        if callback:
            callback(epoch, metrics)
        if mse <= opts.goal:
            reason = "goal"
            break
        if fails >= opts.max_fail:
            reason = "max_fail"
            break
    flat = best[1]
    theta = pack(flat[0::2], flat[1::2])
    sizes = [weights[0].shape[1]] + [w.shape[0] for w in weights]
    train_mse = sse_of(theta, sizes, x, t) / t.size
    val_mse = None if val is None else sse_of(theta, sizes, *val) / val[1].size
    return LMResult(theta, epoch, reason, best[2], train_mse, val_mse, None, history)
