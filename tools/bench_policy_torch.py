"""PyTorch-from-Python reference for `demo-score perf policy`.

The same networks as crates/policy (MLP denoiser, LeRobot-style conditional
U-Net, state-only ACT), the same training step (random batch from an in-memory
dataset, forward, backward, AdamW, EMA for diffusion) and the same inference
(DDIM chunk / one ACT forward), timed the same way. Prints one JSON line.
Peak memory: VmHWM of this process (torch import included, as the Rust side's
includes LibTorch).
"""
import argparse
import json
import math
import time

import torch
from torch import nn
import torch.nn.functional as F

OBS, ACT = 14, 14


def temb(t, dim):
    half = dim // 2
    f = torch.exp(torch.arange(half) * (-math.log(10000) / max(half - 1, 1)))
    a = t.float()[:, None] * f[None]
    return torch.cat([a.sin(), a.cos()], -1)


class Mlp(nn.Module):
    def __init__(self, chunk, cond, hidden, te):
        super().__init__()
        sizes = [chunk + cond + te] + hidden + [chunk]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes, sizes[1:]))
        self.te = te

    def forward(self, x, t, cond):
        h = torch.cat([x, cond, temb(t, self.te)], -1)
        for i, l in enumerate(self.layers):
            h = l(h)
            if i < len(self.layers) - 1:
                h = F.mish(h)
        return h


class ResMlp(nn.Module):
    """The `resmlp` preset's denoiser: input projection, pre-LayerNorm residual
    blocks (Linear, Mish, Linear), output LayerNorm, Mish, projection."""

    def __init__(self, chunk, cond, width, blocks, expansion, te):
        super().__init__()
        self.input = nn.Linear(chunk + cond + te, width)
        self.blocks = nn.ModuleList(
            nn.ModuleList([nn.LayerNorm(width), nn.Linear(width, width * expansion),
                           nn.Linear(width * expansion, width)]) for _ in range(blocks))
        self.out_norm = nn.LayerNorm(width)
        self.output = nn.Linear(width, chunk)
        self.te = te

    def forward(self, x, t, cond):
        h = self.input(torch.cat([x, cond, temb(t, self.te)], -1))
        for norm, fc1, fc2 in self.blocks:
            h = h + fc2(F.mish(fc1(norm(h))))
        return self.output(F.mish(self.out_norm(h)))


class ConvBlock(nn.Module):
    def __init__(self, cin, cout, k, g):
        super().__init__()
        self.block = nn.Sequential(nn.Conv1d(cin, cout, k, padding=k // 2), nn.GroupNorm(g, cout), nn.Mish())

    def forward(self, x):
        return self.block(x)


class Res(nn.Module):
    def __init__(self, cin, cout, cond, k, g):
        super().__init__()
        self.conv1, self.conv2 = ConvBlock(cin, cout, k, g), ConvBlock(cout, cout, k, g)
        self.cond_encoder = nn.Sequential(nn.Mish(), nn.Linear(cond, 2 * cout))
        self.residual_conv = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()
        self.out = cout

    def forward(self, x, c):
        h = self.conv1(x)
        e = self.cond_encoder(c).unsqueeze(-1)
        h = e[:, : self.out] * h + e[:, self.out:]
        return self.conv2(h) + self.residual_conv(x)


class Unet(nn.Module):
    def __init__(self, a, gcond, dims, k=5, g=8, sd=128):
        super().__init__()
        self.sd = sd
        self.diffusion_step_encoder = nn.Sequential(nn.Identity(), nn.Linear(sd, 4 * sd), nn.Mish(), nn.Linear(4 * sd, sd))
        cond = sd + gcond
        io = list(zip([a] + dims[:-1], dims))
        self.down_modules = nn.ModuleList(
            nn.ModuleList([Res(i, o, cond, k, g), Res(o, o, cond, k, g),
                           nn.Conv1d(o, o, 3, 2, 1) if n < len(io) - 1 else nn.Identity()])
            for n, (i, o) in enumerate(io))
        self.mid_modules = nn.ModuleList([Res(dims[-1], dims[-1], cond, k, g) for _ in range(2)])
        self.up_modules = nn.ModuleList(
            nn.ModuleList([Res(i * 2, o, cond, k, g), Res(o, o, cond, k, g), nn.ConvTranspose1d(o, o, 4, 2, 1)])
            for o, i in reversed(io[1:]))
        self.final_conv = nn.Sequential(ConvBlock(dims[0], dims[0], k, g), nn.Conv1d(dims[0], a, 1))
        self.a = a

    def forward(self, x, t, cond):
        b = x.shape[0]
        h = x.view(b, -1, self.a).transpose(1, 2)
        g = torch.cat([self.diffusion_step_encoder(temb(t, self.sd)), cond], -1)
        skips = []
        for r1, r2, down in self.down_modules:
            h = r2(r1(h, g), g)
            skips.append(h)
            h = down(h)
        for m in self.mid_modules:
            h = m(h, g)
        for r1, r2, up in self.up_modules:
            h = torch.cat([h, skips.pop()], 1)
            h = up(r2(r1(h, g), g))
        return self.final_conv(h).transpose(1, 2).reshape(b, -1)


def alphas(T=100):
    f = lambda t: math.cos((t / T + 0.008) / 1.008 * math.pi / 2) ** 2
    out, p = [], 1.0
    for i in range(T):
        p *= 1 - min(1 - f(i + 1) / f(i), 0.999)
        out.append(p)
    return torch.tensor(out)


class Diffusion(nn.Module):
    def __init__(self, net, chunk, ddim):
        super().__init__()
        self.net, self.chunk, self.ddim = net, chunk, ddim
        self.register_buffer("ac", alphas())

    def loss(self, obs, x0, pad):
        b = x0.shape[0]
        t = torch.randint(0, 100, (b,))
        n = torch.randn_like(x0)
        a = self.ac[t][:, None]
        xt = a.sqrt() * x0 + (1 - a).sqrt() * n
        return ((self.net(xt, t, obs) - n) ** 2).mean()

    @torch.no_grad()
    def sample(self, obs):
        x = torch.randn(obs.shape[0], self.chunk)
        ratio = 100 // self.ddim
        for t in reversed(range(0, 100, ratio)):
            tt = torch.full((obs.shape[0],), t)
            eps = self.net(x, tt, obs)
            at = self.ac[t]
            ap = self.ac[t - ratio] if t - ratio >= 0 else torch.tensor(1.0)
            x0 = ((x - (1 - at).sqrt() * eps) / at.sqrt()).clamp(-1, 1)
            eps = (x - at.sqrt() * x0) / (1 - at).sqrt()
            x = ap.sqrt() * x0 + (1 - ap).sqrt() * eps
        return x


class EncLayer(nn.Module):
    def __init__(self, d, h, ff, p):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d, h, dropout=p, batch_first=True)
        self.linear1, self.linear2 = nn.Linear(d, ff), nn.Linear(ff, d)
        self.norm1, self.norm2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.p = p

    def forward(self, x, pos, pad=None):
        q = x + pos
        x = self.norm1(x + F.dropout(self.self_attn(q, q, x, key_padding_mask=pad, need_weights=False)[0], self.p, self.training))
        f = self.linear2(F.dropout(F.relu(self.linear1(x)), self.p, self.training))
        return self.norm2(x + F.dropout(f, self.p, self.training))


class DecLayer(nn.Module):
    def __init__(self, d, h, ff, p):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d, h, dropout=p, batch_first=True)
        self.multihead_attn = nn.MultiheadAttention(d, h, dropout=p, batch_first=True)
        self.linear1, self.linear2 = nn.Linear(d, ff), nn.Linear(ff, d)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.p = p

    def forward(self, x, mem, pos, mpos):
        dr = lambda y: F.dropout(y, self.p, self.training)
        q = x + pos
        x = self.norm1(x + dr(self.self_attn(q, q, x, need_weights=False)[0]))
        x = self.norm2(x + dr(self.multihead_attn(x + pos, mem + mpos, mem, need_weights=False)[0]))
        return self.norm3(x + dr(self.linear2(dr(F.relu(self.linear1(x))))))


class Act(nn.Module):
    def __init__(self, chunk, d, h, ff, nv, ne, nd, latent, p=0.1, kl=10.0):
        super().__init__()
        self.vae_encoder = nn.ModuleList(EncLayer(d, h, ff, p) for _ in range(nv))
        self.vae_encoder_cls_embed = nn.Embedding(1, d)
        self.vae_encoder_robot_state_input_proj = nn.Linear(OBS, d)
        self.vae_encoder_action_input_proj = nn.Linear(ACT, d)
        self.vae_encoder_latent_output_proj = nn.Linear(d, 2 * latent)
        self.register_buffer("vae_encoder_pos_enc", torch.randn(1, chunk + 2, d))
        self.encoder = nn.ModuleList(EncLayer(d, h, ff, p) for _ in range(ne))
        self.decoder = nn.ModuleList(DecLayer(d, h, ff, p) for _ in range(nd))
        self.decoder_norm = nn.LayerNorm(d)
        self.encoder_robot_state_input_proj = nn.Linear(OBS, d)
        self.encoder_latent_input_proj = nn.Linear(latent, d)
        self.encoder_1d_feature_pos_embed = nn.Embedding(2, d)
        self.decoder_pos_embed = nn.Embedding(chunk, d)
        self.action_head = nn.Linear(d, ACT)
        self.chunk, self.d, self.latent, self.kl = chunk, d, latent, kl

    def decode(self, obs, z):
        b = obs.shape[0]
        x = torch.stack([self.encoder_latent_input_proj(z), self.encoder_robot_state_input_proj(obs)], 1)
        pos = self.encoder_1d_feature_pos_embed.weight[None]
        for l in self.encoder:
            x = l(x, pos)
        y = torch.zeros(b, self.chunk, self.d)
        dpos = self.decoder_pos_embed.weight[None]
        for l in self.decoder:
            y = l(y, x, dpos, pos)
        return self.action_head(self.decoder_norm(y)).reshape(b, -1)

    def loss(self, obs, acts, pad):
        b = obs.shape[0]
        tok = torch.cat([self.vae_encoder_cls_embed.weight[None].expand(b, 1, self.d),
                         self.vae_encoder_robot_state_input_proj(obs)[:, None],
                         self.vae_encoder_action_input_proj(acts.view(b, self.chunk, ACT))], 1)
        mask = torch.cat([torch.zeros(b, 2, dtype=torch.bool), pad], 1)
        for l in self.vae_encoder:
            tok = l(tok, self.vae_encoder_pos_enc, mask)
        out = self.vae_encoder_latent_output_proj(tok[:, 0])
        mu, lv = out[:, : self.latent], out[:, self.latent:]
        z = mu + (lv / 2).exp() * torch.randn_like(mu)
        pred = self.decode(obs, z)
        keep = (~pad).float()[..., None]
        l1 = ((pred - acts).abs().view(b, self.chunk, ACT) * keep).mean()
        kld = (0.5 * (mu ** 2 + lv.exp() - lv - 1)).sum(-1).mean()
        return l1 + self.kl * kld

    @torch.no_grad()
    def sample(self, obs):
        return self.decode(obs, torch.zeros(obs.shape[0], self.latent))


def build(name):
    if name == "diffusion-mlp-cpu":
        return Diffusion(Mlp(16 * ACT, 2 * OBS, [256, 256, 256], 64), 16 * ACT, 10), 2, 16, 256, True
    if name == "diffusion-resmlp-cpu":
        return Diffusion(ResMlp(16 * ACT, 2 * OBS, 256, 3, 4, 64), 16 * ACT, 10), 2, 16, 256, True
    if name == "diffusion-unet-paper":
        return Diffusion(Unet(ACT, 2 * OBS, [256, 512, 1024]), 16 * ACT, 16), 2, 16, 256, True
    if name == "act-cpu":
        return Act(16, 64, 4, 256, 2, 2, 1, 16), 1, 16, 64, False
    if name == "act-paper":
        return Act(100, 512, 8, 3200, 4, 4, 1, 32), 1, 100, 64, False
    raise SystemExit(f"unknown network {name}")


def peak_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--network", required=True)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--infer", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    model, to, h, batch, ema = build(a.network)
    frames = 5000
    obs_all = torch.rand(frames, OBS) * 2 - 1
    act_all = torch.rand(frames, ACT) * 2 - 1
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, betas=(0.95, 0.999), weight_decay=1e-6)
    shadow = [p.detach().clone() for p in model.parameters()] if ema else None

    def step(i):
        idx = torch.randint(0, frames - h - to, (batch,))
        obs = torch.stack([obs_all[idx + k] for k in range(to)], 1).reshape(batch, -1)
        acts = torch.stack([act_all[idx + k] for k in range(h)], 1).reshape(batch, -1)
        pad = torch.zeros(batch, h, dtype=torch.bool)
        loss = model.loss(obs, acts, pad)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if shadow is not None:
            d = min(1 - (1 + i) ** -0.75, 0.9999)
            with torch.no_grad():
                for s, p in zip(shadow, model.parameters()):
                    s.mul_(d).add_(p, alpha=1 - d)

    model.train()
    # The model's arithmetic per training step (matmuls, convolutions,
    # attention; forward and backward), counted by PyTorch itself. The Rust
    # networks have the same shapes, so the count serves both sides.
    from torch.utils.flop_counter import FlopCounterMode
    with FlopCounterMode(display=False) as counter:
        step(0)
    flops = counter.get_total_flops()
    for i in range(a.warmup):
        step(i)
    t0 = time.perf_counter()
    for i in range(a.steps):
        step(i)
    train_s = time.perf_counter() - t0
    model.eval()
    obs = torch.rand(1, to * OBS) * 2 - 1
    model.sample(obs)
    t0 = time.perf_counter()
    for _ in range(a.infer):
        model.sample(obs)
    infer_s = time.perf_counter() - t0
    print(json.dumps({
        "network": a.network,
        "parameters": sum(p.numel() for p in model.parameters()),
        "steps_per_s": a.steps / train_s,
        "infer_ms_per_chunk": 1000 * infer_s / a.infer,
        "peak_rss_mb": peak_mb(),
        "train_flops_per_step": flops,
        "torch": torch.__version__,
    }))


if __name__ == "__main__":
    main()
