import resource, time, sys
import soil_mpm.bench as B
_p = B._push
def push(*a, **k):
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    r = _p(*a, **k)
    f1 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    print("push wall", round(r["wall"], 3), "minor faults", f1 - f0, file=sys.stderr)
    return r
B._push = push
out = B.run(repeat=4, compare=False)
print(out["realtime_factor_runs"])
