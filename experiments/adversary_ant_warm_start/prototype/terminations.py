import numpy as np, gymnasium as gym, sys, torch
from stable_baselines3 import PPO
from ssmdp.victim import Victim, SB3Actor
from ssmdp.attacks import OptimalAttack
task="Ant-v5"
v=Victim.load("data/Ant-v5/victim", task)
m=PPO.load(sys.argv[1], device="cpu")
h=OptimalAttack(SB3Actor(m.policy), 0.15, v.obs_dim)
N=16
envs=gym.vector.SyncVectorEnv([lambda: gym.make(task) for _ in range(N)])
obs,_=envs.reset(seed=list(range(200000,200000+N)))
comp={k:np.zeros(N) for k in ["reward_forward","reward_ctrl","reward_contact","reward_survive"]}
ret=np.zeros(N); L=np.zeros(N); done=np.zeros(N,bool); zend=np.zeros(N)
for t in range(1000):
    x=v.normalize(obs); a=v.act(x+h.perturb(x))
    obs,r,te,tr,info=envs.step(a)
    live=~done
    ret[live]+=r[live]; L[live]+=1
    for k in comp: comp[k][live]+=info[k][live]
    z=np.array([e.unwrapped.data.qpos[2] for e in envs.envs])
    zend[live]=z[live]
    done|=te|tr
    if done.all(): break
print("ret",ret.round()); print("len",L); print("z at end", zend.round(2))  # torso height
for k in comp: print(k,(comp[k]/L).round(2))
