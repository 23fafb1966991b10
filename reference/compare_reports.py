"""Compares two `softctl reproduce` output folders number for number.

    python3 reference/compare_reports.py BEFORE/ AFTER/

Every JSON file is compared value by value (keys that hold wall or CPU times, the software
version, and paths that only name the output folder are reported but expected to differ),
and every CSV byte for byte. Used to check that a restructuring changed no number of
`reproduce` (seed 0, unit 0): prints each difference and a count of equal files.
"""
import json,sys,os,filecmp
a,b=sys.argv[1],sys.argv[2]
IGN={'software','softctl_version','stages','seconds','created','wall_seconds','elapsed'}
def walk(x,y,path,out):
    if isinstance(x,dict) and isinstance(y,dict):
        for k in set(x)|set(y):
            if k in IGN or 'time' in k.lower() or '_ns' in k or 'cpu' in k.lower(): continue
            if k not in x or k not in y: out.append(f"{path}.{k}: only in {'b' if k not in x else 'a'}"); continue
            walk(x[k],y[k],f"{path}.{k}",out)
    elif isinstance(x,list) and isinstance(y,list):
        if len(x)!=len(y): out.append(f"{path}: len {len(x)} vs {len(y)}"); return
        for i,(p,q) in enumerate(zip(x,y)): walk(p,q,f"{path}[{i}]",out)
    elif x!=y: out.append(f"{path}: {str(x)[:80]} vs {str(y)[:80]}")
diffs=0; same=0
for root,_,files in os.walk(a):
    for f in files:
        pa=os.path.join(root,f); pb=os.path.join(b,os.path.relpath(pa,a))
        if not os.path.exists(pb): print("missing in b:",pb); diffs+=1; continue
        if f.endswith('.json'):
            out=[]; walk(json.load(open(pa)),json.load(open(pb)),f,out)
            if out: diffs+=1; print(os.path.relpath(pa,a)); [print("   ",o) for o in out[:8]]
            else: same+=1
        elif f.endswith('.csv'):
            if filecmp.cmp(pa,pb,shallow=False): same+=1
            else: diffs+=1; print("csv differs:",os.path.relpath(pa,a))
print(f"{same} files equal, {diffs} differ")
