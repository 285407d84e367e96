"""Probe (validation seeds only): does theta_r meet its bar when it starts from the mode-agnostic student (the same
driver as the rain expert, distilled on 3x the states in all weathers) instead of the rain-only student?"""
import json, sys, time
sys.path.insert(0, "/work/scratch47/tools")
from temperature_probe import probe_seeds
from colalib.pipeline.config import get_preset
from colalib.learn import models
from colalib.learn.modelfile import load
from colalib.learn.lockstep import evaluate_policy


def main():
    p = get_preset("default"); seeds = probe_seeds(p, 30); t0 = time.time()
    out = json.load(open("/work/probes/diag_r.ws.json"))
    def drive(tag, actor, mode):
        df = evaluate_policy(p, mode, actor, seeds, n_jobs=2, desc=f"{tag} {mode}")
        out[f"{tag} {mode}"] = dict(ret=float(df.reward.mean()), crash=float(df.collided.mean()),
                                    speed=float(df.mean_speed.mean()), returns=df.reward.tolist())
        print(tag, mode, {k: v for k, v in out[f"{tag} {mode}"].items() if k != "returns"}, flush=True)
        json.dump(out, open("/work/probes/diag_r.json", "w"))
    ws = models.load_actor_critic(p, "warmstart")
    key = load(models.model_dir(p) / "warmstart.pt")["key"]
    t = models.train_models(p, [("theta_r", "aligned")], init=(ws[0], ws[1], {**ws[2], "key": key}))
    a, c, info = t["theta_r"]
    out["theta_r_from_agnostic"] = {k: info.get(k) for k in ("seconds", "snapshot", "snapshot_steps")}
    drive("theta_r_from_agnostic", a, "rainy")
    drive("theta_r_from_agnostic", a, "cloudy")
    out["wall"] = time.time() - t0; json.dump(out, open("/work/probes/diag_r.json", "w"))


if __name__ == "__main__":
    main()
