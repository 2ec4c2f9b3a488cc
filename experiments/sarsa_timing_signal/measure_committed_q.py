import sys, time, json
from functools import partial
import numpy as np, torch
torch.set_num_threads(1)
from ssmdp.victim import Victim
from ssmdp.attacks import OptimalAttack
from ssmdp.sarsa import load_q, q_values
from ssmdp.gates import Tentative
from ssmdp.timing_signal import measure
task=sys.argv[1]; eps={"Hopper-v5":0.075,"HalfCheetah-v5":0.15,"Walker2d-v5":0.05,"Ant-v5":0.15}[task]
d=f"data/{task}"
v=Victim.load(d+"/victim",task); a=OptimalAttack.load(d+"/adversary",eps,v.obs_dim)
q=load_q(d+"/sarsa/q.pt",v.obs_dim,v.act_dim)
t0=time.time()
sig=measure(v,a,Tentative(partial(q_values,q),v,0.0).tentative,task,range(1000000,1000010),200,200,0.99)
print(task, sig.correlations(), "t std", sig.t.std(), "gap std", sig.gap.std(), time.time()-t0)
