"""`l2s train`: DreamerV3-style training on the in-process batched environment (setting RL).

Read top to bottom: collect one step in every environment with the current actor, store it,
then do as many updates as the train ratio owes (world model on a replayed batch, then actor
and critic on rollouts imagined from its posterior states). Logs go to train_log.csv, the
learning curve to curve.png; checkpoints (weights, optimisers, replay, counters) every few
minutes and at the end, so `--resume` continues where a run stopped. `--minutes` is the total
wall-clock budget of the run, resumed parts included.

`--commonroad DIR --real-envs K`: K of the environments drive the train side of DIR's
map-disjoint split (train_data.py) instead of the synthetic suite. `--init CKPT` starts from
another run's weights (fresh optimisers and replay; the actor collects from the first step).
"""
from __future__ import annotations

import csv
import gc
import json
import os
import shlex
import sys
import time
from collections import deque
from dataclasses import asdict, dataclass

import numpy as np
import torch

from l2s.core.action import from_unit
from l2s.core.observation_spec import OBS_KEYS
from l2s.planner.buffers import set_planner_threads
from l2s.sim import observation as om
from l2s.sim.env import BatchedEnv, training_config
from l2s.sim.generator import generate_scenario
from l2s.world_model.agent import INIT_MEAN
from l2s.world_model.build import build
from l2s.world_model.config import WMConfig
from l2s.world_model.device import select_device, to_torch
from l2s.world_model.replay import Replay
from l2s.world_model.rssm import RSSM
from l2s.world_model.train_data import RealTraffic, TrainDataError

CHECKPOINT_EVERY_S = 300.0
FINAL_SAVE_RESERVE_S = 15.0      # stop this early so the final checkpoint fits the budget
LOG_EVERY_S = 30.0


@dataclass
class Rollout:
    """What the batched environments carry from one step to the next: the observation, the
    posterior state that filtered it, the previous action (zero after a reset), is_first."""
    obs: dict[str, np.ndarray]
    state: dict[str, torch.Tensor]
    prev: torch.Tensor
    is_first: np.ndarray


class TrainLog:
    """train_log.csv, appended to on resume; the header is written with the first row."""

    def __init__(self, path: str, append: bool):
        self.fh = open(path, "a" if append else "w", newline="")
        self.header = not append
        self.writer: csv.DictWriter | None = None

    def write(self, row: dict) -> None:
        if self.writer is None:
            self.writer = csv.DictWriter(self.fh, fieldnames=list(row))
            if self.header:
                self.writer.writeheader()
        self.writer.writerow(row)
        self.fh.flush()

    def close(self) -> None:
        self.fh.close()


class Every:
    """Due once per period of wall-clock time (log rows, checkpoints), or when forced; the
    period restarts whenever it was due."""

    def __init__(self, period_s: float):
        self.period_s, self.last = period_s, time.time()

    def due(self, now: float, force: bool = False) -> bool:
        if force or now - self.last >= self.period_s:
            self.last = now
            return True
        return False


def init_config(checkpoint: str) -> WMConfig:
    """The world-model config a run started from `checkpoint` (a folder with model.pt) must
    keep: the checkpoint's, so its weights fit."""
    path = os.path.join(checkpoint, "model.pt")
    if not os.path.exists(path):
        raise TrainDataError("--init", f"no model.pt in {checkpoint}")
    return WMConfig(**torch.load(path, map_location="cpu", weights_only=False)["config"])


class Trainer:
    def __init__(self, cfg: WMConfig, out: str, seed: int = 0, device: str | None = None,
                 minutes: float = 60.0, command: str = "", real: RealTraffic | None = None,
                 init: str | None = None, agent_domain: str = "scene"):
        self.cfg, self.out, self.seed, self.minutes = cfg, out, seed, minutes
        self.env_config = training_config("RL", agent_domain).validate()
        self.real = real.validate(cfg.envs) if real is not None else None
        self.init = init
        self.t_start = time.time()        # the budget covers set-up (scenario pool) too
        self.device = select_device(device)
        self.spec = om.SPEC                 # the observation the environments build
        torch.manual_seed(seed)
        np.random.seed(seed)
        torch.set_num_threads(max(1, os.cpu_count() or 1))
        set_planner_threads(1)
        self.wm, self.ac = build(cfg, self.device, self.spec)
        self.opt_wm = torch.optim.Adam(self.wm.parameters(), cfg.lr_model, eps=1e-8)
        self.opt_actor = torch.optim.Adam(self.ac.actor.parameters(), cfg.lr_actor, eps=1e-5)
        self.opt_critic = torch.optim.Adam(self.ac.critic.parameters(), cfg.lr_critic, eps=1e-5)
        self.init_record = None          # set by run(): the weights the run started from
        # how its agent is served (`checkpoints.first_burn_in_of`), measured after training
        # and written into config.json: a resumed run keeps it, a fresh one starts without
        self.inference_record: dict = {}
        self.replay = Replay(cfg.envs, cfg.replay_capacity, seed, self.spec)
        t0 = time.time()
        pool = [generate_scenario("train", seed, i).prepare() for i in range(cfg.scenario_pool)]
        print(f"generated {len(pool)} train scenarios in {time.time() - t0:.1f} s",
              file=sys.stderr, flush=True)
        pools, self.real_record = [pool] * cfg.envs, None
        if self.real is not None:     # the first real.envs environments drive real files
            real_pool, self.real_record = self.real.load()
            pools = [real_pool] * self.real.envs + [pool] * (cfg.envs - self.real.envs)
        self.is_real = np.array([p is not pool for p in pools])
        self.envs = BatchedEnv(cfg.envs, suite="train", seed=seed, setting="RL",
                               config=self.env_config, pools=pools)
        self.rng = np.random.default_rng(seed + 1)
        self.env_steps = self.updates = self.episodes = 0
        self.elapsed_before = 0.0
        self.recent = deque(maxlen=200)   # (outcome, return, length, feasible share, real)
        self.ep_return = np.zeros(cfg.envs)
        self.ep_len = np.zeros(cfg.envs, np.int64)
        self.ep_feasible = np.zeros(cfg.envs)
        self.command = command
        os.makedirs(out, exist_ok=True)

    # ---------------------------------------------------------------- state
    def _load_init(self, init: str) -> dict:
        """Another run's weights (the architecture must be this run's); its record."""
        model = torch.load(os.path.join(init, "model.pt"), map_location=self.device,
                           weights_only=False)
        try:
            self.wm.load_state_dict(model["wm"])
            self.ac.load_state_dict(model["ac"])
        except RuntimeError as exc:
            raise TrainDataError("--init", f"its weights do not fit this config "
                                 f"({str(exc).splitlines()[0]})") from None
        return {"checkpoint": os.path.abspath(init), "counters": model.get("counters", {})}

    def save(self) -> None:
        torch.save({"wm": self.wm.state_dict(), "ac": self.ac.state_dict(),
                    "config": self.cfg.to_dict(), "observation": self.spec.to_dict(),
                    "counters": {"env_steps": self.env_steps, "updates": self.updates,
                                 "episodes": self.episodes, "elapsed_s": self.elapsed()},
                    "seed": self.seed}, os.path.join(self.out, "model.pt"))
        torch.save({"opt_wm": self.opt_wm.state_dict(), "opt_actor": self.opt_actor.state_dict(),
                    "opt_critic": self.opt_critic.state_dict(),
                    "rng": self.rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
                    "replay_rng": self.replay.rng.bit_generator.state},
                   os.path.join(self.out, "train_state.pt"))
        self.replay.save(os.path.join(self.out, "replay.npz"))
        with open(os.path.join(self.out, "config.json"), "w") as fh:
            json.dump({**({"inference": self.inference_record} if self.inference_record
                          else {}),
                       "world_model": self.cfg.to_dict(), "seed": self.seed,
                       "minutes": self.minutes, "device": str(self.device),
                       "suite": "train", "setting": "RL",
                       "env": asdict(self.env_config),
                       "real_traffic": self.real_record, "init": self.init_record,
                       "counters": {"env_steps": self.env_steps, "updates": self.updates,
                                    "episodes": self.episodes,
                                    "elapsed_s": round(self.elapsed(), 1)}},
                      fh, indent=1, default=str)
        self.plot()

    def load(self) -> None:
        model = torch.load(os.path.join(self.out, "model.pt"), map_location=self.device,
                           weights_only=False)
        state = torch.load(os.path.join(self.out, "train_state.pt"), map_location="cpu",
                           weights_only=False)
        self.wm.load_state_dict(model["wm"])
        self.ac.load_state_dict(model["ac"])
        self.opt_wm.load_state_dict(state["opt_wm"])
        self.opt_actor.load_state_dict(state["opt_actor"])
        self.opt_critic.load_state_dict(state["opt_critic"])
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        self.replay.load(os.path.join(self.out, "replay.npz"))
        self.replay.rng.bit_generator.state = state["replay_rng"]
        c = model["counters"]
        self.env_steps, self.updates, self.episodes = c["env_steps"], c["updates"], c["episodes"]
        self.elapsed_before = c["elapsed_s"]

    def elapsed(self) -> float:
        return self.elapsed_before + (time.time() - self.t_start)

    # --------------------------------------------------------------- update
    def update(self) -> dict:
        cfg = self.cfg
        batch = to_torch(self.replay.sample(cfg.batch, cfg.seq), self.device)
        self.opt_wm.zero_grad(set_to_none=True)
        wm_loss, post, metrics = self.wm.loss(batch)
        wm_loss.backward()
        torch.nn.utils.clip_grad_norm_(self.wm.parameters(), cfg.grad_clip)
        self.opt_wm.step()
        self.opt_actor.zero_grad(set_to_none=True)
        actor_loss, critic_loss, ac_metrics = self.ac.losses(self.wm, post,
                                                              batch["cont"].reshape(-1))
        actor_loss.backward()
        torch.nn.utils.clip_grad_norm_(self.ac.actor.parameters(), cfg.grad_clip)
        self.opt_actor.step()
        self.opt_critic.zero_grad(set_to_none=True)
        critic_loss.backward()
        torch.nn.utils.clip_grad_norm_(self.ac.critic.parameters(), cfg.grad_clip)
        self.opt_critic.step()
        self.ac.update_slow()
        self.updates += 1
        metrics.update(ac_metrics)
        return metrics

    # -------------------------------------------------------------- collect
    def _record(self, stream: int, obs: dict, action, reward, cont, first) -> None:
        """obs: one environment's observation (not batched)."""
        rec = {k: obs[k] for k in OBS_KEYS}
        rec.update(action=action, reward=reward, cont=cont, is_first=first)
        self.replay.add(stream, rec)

    @torch.no_grad()
    def policy(self, obs: dict, state: dict, prev_action: torch.Tensor, is_first: np.ndarray):
        t = {k: torch.as_tensor(obs[k], device=self.device, dtype=torch.float32) for k in OBS_KEYS}
        embed = self.wm.encode(t)
        first = torch.as_tensor(is_first, device=self.device, dtype=torch.float32)
        post, _ = self.wm.rssm.obs_step(state, prev_action, embed, first)
        action = self.ac.actor.sample(RSSM.feat(post))
        return post, action

    def run(self, resume: bool = False) -> None:
        """Collect a step in every environment, do the updates the train ratio owes, log and
        checkpoint when due; until the budget is spent, then a final checkpoint."""
        if resume:
            self.load()
            with open(os.path.join(self.out, "config.json")) as fh:
                saved = json.load(fh)
            self.init_record = saved.get("init")
            self.inference_record = saved.get("inference", {})
            print(f"resumed at {self.env_steps} env steps, {self.updates} updates, "
                  f"{self.elapsed_before / 60:.1f} min", file=sys.stderr)
        elif self.init:
            self.init_record = self._load_init(self.init)
        with open(os.path.join(self.out, "command.txt"), "w") as fh:
            fh.write(self.command + "\n")
        log_path = os.path.join(self.out, "train_log.csv")
        log = TrainLog(log_path, append=resume and os.path.exists(log_path))
        rollout = self.start_rollout()
        log_every, checkpoint_every = Every(LOG_EVERY_S), Every(CHECKPOINT_EVERY_S)
        metrics: dict = {}
        budget = max(self.minutes * 60.0 - FINAL_SAVE_RESERVE_S, 1.0)
        try:
            while self.elapsed() < budget:
                rollout = self.collect(rollout)
                metrics = self.update_as_owed() or metrics
                now = time.time()
                if log_every.due(now, force=self.elapsed() >= budget):
                    self.log(log, metrics)
                if checkpoint_every.due(now):
                    self.save()
        finally:
            log.close()
            self.save()

    def start_rollout(self) -> Rollout:
        """Reset every environment and store the first observations."""
        n = self.cfg.envs
        obs = self.envs.reset()
        for i in range(n):
            self._record(i, {k: obs[k][i] for k in OBS_KEYS}, np.zeros(3), 0.0, 1.0, 1.0)
        return Rollout(obs, self.wm.rssm.initial(n, self.device),
                       torch.zeros(n, 3, device=self.device), np.ones(n))

    def collect(self, r: Rollout) -> Rollout:
        """One step in every environment: random actions around the initial mean until the
        replay holds `prefill` steps (the posterior is filtered all the same), then the
        actor's samples; a run started from other weights (--init) uses its actor from the
        first step."""
        n = self.cfg.envs
        if len(self.replay) < self.cfg.prefill and self.init is None:
            action = torch.as_tensor(self.rng.normal(0, 0.15, (n, 3)) + INIT_MEAN,
                                     dtype=torch.float32)
            state, _ = self.policy(r.obs, r.state, r.prev, r.is_first)
        else:
            state, action = self.policy(r.obs, r.state, r.prev, r.is_first)
        a_np = action.cpu().numpy().clip(-1, 1)
        obs_next, rew, term, trunc, infos = self.envs.step(from_unit(a_np))
        self.env_steps += n
        is_first = np.zeros(n)
        for i, info in enumerate(infos):
            this = {k: obs_next[k][i] for k in OBS_KEYS}
            is_first[i] = self._store(i, info, this, a_np[i], rew[i], term[i], trunc[i])
        prev = torch.as_tensor(a_np, device=self.device) * torch.as_tensor(
            1.0 - is_first, device=self.device, dtype=torch.float32).unsqueeze(-1)
        return Rollout(obs_next, state, prev, is_first)

    def _store(self, i: int, info: dict, obs: dict, action, reward, term, trunc) -> float:
        """Record environment i's step and keep its episode statistics; at an episode's end
        the final observation, then the next episode's first. Returns is_first."""
        self.ep_return[i] += reward
        self.ep_len[i] += 1
        self.ep_feasible[i] += info["stats"]["counts"]["feasible"]
        if not (term or trunc):
            self._record(i, obs, action, reward, 1.0, 0.0)
            return 0.0
        self._record(i, info["final_observation"], action, reward, 0.0 if term else 1.0, 0.0)
        self._record(i, obs, np.zeros(3), 0.0, 1.0, 1.0)
        self.recent.append((info["outcome"], self.ep_return[i], self.ep_len[i],
                            self.ep_feasible[i] / max(self.ep_len[i], 1), self.is_real[i]))
        self.episodes += 1
        self.ep_return[i] = self.ep_len[i] = self.ep_feasible[i] = 0
        return 1.0

    def update_as_owed(self) -> dict | None:
        """The updates the train ratio owes for the steps collected so far (none before the
        prefill); the last update's metrics, None if there was none."""
        cfg, metrics = self.cfg, None
        if len(self.replay) >= cfg.prefill:
            owed = self.env_steps * cfg.train_ratio / (cfg.batch * cfg.seq)
            while self.updates < owed:
                metrics = self.update()
        return metrics

    def log(self, log: TrainLog, metrics: dict) -> None:
        row = self.log_row(metrics)
        log.write(row)
        print(" ".join(f"{k}={v}" for k, v in row.items() if k in (
            "minutes", "env_steps", "updates", "episodes", "success_rate",
            "feasible_share", "return", "wm_loss")), file=sys.stderr, flush=True)

    def log_row(self, metrics: dict) -> dict:
        rec = list(self.recent)
        outcomes = [r[0] for r in rec]
        row = {"minutes": round(self.elapsed() / 60, 2), "env_steps": self.env_steps,
               "updates": self.updates, "episodes": self.episodes,
               "success_rate": round(outcomes.count("success") / len(rec), 4) if rec else 0.0,
               "collision_rate": round(outcomes.count("collision") / len(rec), 4) if rec else 0.0,
               "planner_failure_rate": round(outcomes.count("planner_failure") / len(rec), 4)
               if rec else 0.0,
               "return": round(float(np.mean([r[1] for r in rec])), 4) if rec else 0.0,
               "episode_length": round(float(np.mean([r[2] for r in rec])), 1) if rec else 0.0,
               "feasible_share": round(float(np.mean([r[3] for r in rec])), 4) if rec else 0.0}
        real = [r[0] for r in rec if r[4]]
        row["real_episodes"] = len(real)      # of the last 200, and their success rate
        row["real_success_rate"] = round(real.count("success") / len(real), 4) if real else 0.0
        for k in ("wm_loss", "wm_ego", "wm_obstacles_card", "wm_obstacles_elems",
                  "wm_lanelets_card", "wm_reward", "wm_cont", "wm_dyn", "wm_rep", "actor_loss",
                  "critic_loss", "imag_return", "entropy", "ret_scale"):
            row[k] = round(metrics.get(k, float("nan")), 5)
        return row

    def plot(self) -> None:
        path = os.path.join(self.out, "train_log.csv")
        if not os.path.exists(path):
            return
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        with open(path) as fh:
            rows = list(csv.DictReader(fh))
        if not rows:
            return
        x = [int(r["env_steps"]) for r in rows]
        fig, ax = plt.subplots(1, 3, figsize=(14, 3.8))
        ax[0].plot(x, [float(r["success_rate"]) for r in rows], label="success")
        ax[0].plot(x, [float(r["feasible_share"]) for r in rows], label="feasible share")
        ax[0].plot(x, [float(r["planner_failure_rate"]) for r in rows], label="planner failure")
        if self.real is not None:
            ax[0].plot(x, [float(r.get("real_success_rate") or 0) for r in rows],
                       label="success, real files")
        ax[0].set_ylim(0, 1.02)
        ax[0].legend()
        ax[1].plot(x, [float(r["return"]) for r in rows])
        ax[1].set_title("episode return")
        ax[2].plot(x, [float(r["wm_loss"]) for r in rows])
        ax[2].set_yscale("log")
        ax[2].set_title("world-model loss")
        for a in ax:
            a.set_xlabel("environment steps")
        mix = (f" + real files in {self.real.envs} of {self.cfg.envs} envs" if self.real
               else "")
        fig.suptitle(f"l2s training (train suite{mix}, setting RL, last 200 episodes)")
        fig.tight_layout()
        fig.savefig(os.path.join(self.out, "curve.png"), dpi=100)
        plt.close(fig)


def main(minutes: float, out: str, device: str | None, seed: int, resume: bool,
         config: WMConfig | None = None, real: RealTraffic | None = None,
         init: str | None = None, agent_domain: str = "scene") -> None:
    """Train with `config` (default WMConfig()); a resumed run keeps the config, the real
    traffic, the starting weights and the agent's domain it started with."""
    cfg = config or WMConfig()
    command = "l2s train " + " ".join(shlex.quote(a) for a in sys.argv[2:])
    if resume and os.path.exists(os.path.join(out, "config.json")):
        with open(os.path.join(out, "config.json")) as fh:
            saved = json.load(fh)
        cfg = WMConfig(**saved["world_model"])
        rec = saved.get("real_traffic")
        real = RealTraffic(rec["directory"], rec["envs"]) if rec else None
        init = (saved.get("init") or {}).get("checkpoint")
        agent_domain = saved["env"].get("agent_domain", "paper")   # older runs: the paper's
    trainer = Trainer(cfg, out, seed, device, minutes, command, real, init, agent_domain)
    try:
        trainer.run(resume=resume)
    finally:
        # the real environments hold the drivability checker's objects in reference cycles;
        # freed before the interpreter exits, nanobind has no "leaked instance" to report
        trainer = None
        gc.collect()


