"""Per-run P_max (and the mean run's) of each strategy from OUT/SCENARIO/STRATEGY/rounds.csv."""
import csv, sys, collections, os
out=sys.argv[1]
for sc in sorted(os.listdir(out)):
    d=os.path.join(out,sc)
    if not os.path.isdir(d) or sc=='data': continue
    for st in sorted(os.listdir(d)):
        f=os.path.join(d,st,'rounds.csv')
        if not os.path.exists(f): continue
        runs=collections.defaultdict(dict)
        for r in csv.DictReader(open(f)):
            if r['p']!='': runs[r['run']][int(r['frame'])]=float(r['p'])
        pm={k:max(v.values()) for k,v in runs.items()}
        frames=sorted(set.intersection(*[set(v) for v in runs.values()]))
        mean=max(sum(runs[k][fr] for k in runs)/len(runs) for fr in frames)
        p0=sum(runs[k][0] for k in runs)/len(runs)
        print(f"{sc:14s} {st:16s} P0 {p0:.3f} mean-run P_max {mean:.3f} per run "+' / '.join(f'{pm[k]:.3f}' for k in sorted(pm)))
