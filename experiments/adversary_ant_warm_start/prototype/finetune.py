import numpy as np, torch, time, sys
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize
from ssmdp.config import load_params, episode_seeds
from ssmdp.victim import Victim, SB3Actor
from ssmdp.attacks import OptimalAttack
from ssmdp.rollout import rollout
from ssmdp.mdp import SAMDP
from ssmdp.ppo import build_ppo, SelectBest
torch.set_num_threads(1); torch.manual_seed(0)
task="Ant-v5"; eps=0.15
p=load_params("params.yaml")
v=Victim.load("data/Ant-v5/victim", task)
class PGD:
    epsilon=eps
    def perturb(self, x):
        x=torch.as_tensor(x); d=torch.zeros_like(x).uniform_(-eps,eps).requires_grad_()
        for _ in range(10):
            a=v.actor(x+d); f=(a.clamp(-1,1)**2).sum()
            g,=torch.autograd.grad(f, d)
            d=(d+eps/4*g.sign()).clamp(-eps,eps).detach().requires_grad_()
        return d.detach().numpy()
pgd=PGD()
settings=p.adversary.scan_settings(task)[0]  # lr 1e-3
venv=VecNormalize(SAMDP(make_vec_env(task, n_envs=16, seed=0), v, eps), norm_obs=False, norm_reward=True, gamma=0.99)
model=build_ppo(settings, venv, seed=0)
actor=SB3Actor(model.policy)
params_bc=list(model.policy.mlp_extractor.policy_net.parameters())+list(model.policy.action_net.parameters())
opt=torch.optim.Adam(params_bc, lr=1e-3)
X=[];Y=[]
sel=episode_seeds(200000,10)
for rnd in range(3):
    # round 0: states under PGD; later: states under the current distilled attack (DAgger), PGD labels
    def grab(s):
        X.append(s.x); Y.append(pgd.perturb(s.x)/eps)
    adv = pgd if rnd==0 else OptimalAttack(actor, eps, v.obs_dim)
    rollout(v, task, list(range(1000*rnd, 1000*rnd+48)), adversary=adv, n_envs=16, on_step=grab)
    Xt=torch.as_tensor(np.concatenate(X)); Yt=torch.as_tensor(np.concatenate(Y))
    for it in range(4000):
        i=torch.randint(0,len(Xt),(256,))
        loss=((actor(Xt[i]).clamp(-1.5,1.5)-Yt[i])**2).mean()
        opt.zero_grad(); loss.backward(); opt.step()
    r=rollout(v, task, sel, adversary=OptimalAttack(actor, eps, v.obs_dim), n_envs=16)
    print(f"round {rnd}: {len(Xt)} samples, loss {loss.item():.3f}, selection {r.returns.mean():.1f} ± {r.returns.std():.1f} len {r.lengths.mean():.0f}", flush=True)
model.save("/tmp/distill/bc_dagger.zip")
def evaluate(m):
    r=rollout(v, task, sel, adversary=OptimalAttack(SB3Actor(m.policy), eps, v.obs_dim), n_envs=16)
    return {"score": float(r.returns.mean()), "std": float(r.returns.std()), "len": float(r.lengths.mean())}
print("start", evaluate(model), flush=True)
select=SelectBest(100000, evaluate, lambda m: m.save("/tmp/distill/ft_best.zip"))
model.learn(total_timesteps=int(sys.argv[1]), callback=select)
for row in select.selection.curve: print(row)
