import sys
import torch
from torch import nn
import ssmdp.sarsa as S
from ssmdp.ibp import interval_bounds
class AdvQ(nn.Module):
    def __init__(self, obs_dim, act_dim, hidden):
        super().__init__()
        self.obs_dim, self.act_dim, self.hidden = obs_dim, act_dim, list(hidden)
        def mlp(i):
            layers=[]; w=i
            for h in hidden: layers += [nn.Linear(w,h), nn.ReLU()]; w=h
            layers.append(nn.Linear(w,1)); return nn.Sequential(*layers)
        self.v = mlp(obs_dim); self.net = mlp(obs_dim+act_dim)
    def forward(self, x, a):
        return (self.v(x) + self.net(torch.cat([x,a],-1))).squeeze(-1)
    def action_bounds(self, x, a, radius):
        lb, ub = interval_bounds(self.net, torch.cat([x,a-radius],-1), torch.cat([x,a+radius],-1))
        v = self.v(x)
        return (v+lb).squeeze(-1), (v+ub).squeeze(-1)
S.QNetwork = AdvQ
sys.argv = sys.argv[:1] + sys.argv[1:]
exec(open(__file__.replace("_advantage_head", "")).read())
