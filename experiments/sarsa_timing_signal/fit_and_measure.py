import sys, time
from functools import partial
import numpy as np, torch
torch.set_num_threads(1)
from ssmdp.victim import Victim
from ssmdp.attacks import OptimalAttack
from ssmdp.sarsa import q_values, fit_robust_sarsa
from ssmdp.config import load_params
from ssmdp.gates import Tentative, RandomGate
from ssmdp.timing_signal import measure
from ssmdp.behaviour import collect, concatenate, GaussianBehaviour, policy_std
task=sys.argv[1]; iters=int(sys.argv[2])
P=load_params("params.yaml")
s=P.sarsa.model_copy(update={"iterations":iters,"weight":float(sys.argv[3])})
eps=P.epsilon[task]; d=f"data/{task}"
v=Victim.load(d+"/victim",task); a=OptimalAttack.load(d+"/adversary",eps,v.obs_dim)
t0=time.time()
base=300000
parts=[collect(v,task,range(base,base+50),16)]
parts.append(collect(v,task,range(base+50,base+100),16,behaviour=GaussianBehaviour(v,policy_std(v),seed=base)))
for i,p in enumerate([0.1,0.3,0.5,0.7,0.9]):
    parts.append(collect(v,task,range(base+100+20*i,base+120+20*i),16,adversary=a,gate=RandomGate(p,800000+1000+i)))
tr=concatenate(parts); print("transitions",len(tr),"collect s",time.time()-t0, "std", policy_std(v), flush=True)
t0=time.time()
q,h=fit_robust_sarsa(tr,s,seed=0)
print("fit s",time.time()-t0, h[-1], flush=True)
sig=measure(v,a,Tentative(partial(q_values,q),v,0.0).tentative,task,range(1000000,1000010),200,200,0.99)
print(task, iters, sig.correlations(), "t std", sig.t.std(), "gap std", sig.gap.std(), flush=True)
