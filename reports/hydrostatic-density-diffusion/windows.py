import csv,sys
d=sys.argv[1]
rows=list(csv.DictReader(open(f'{d}/probes.csv')))
for lo,hi in [(0.2,0.4),(0.4,0.6),(1.0,1.2),(1.8,2.0)]:
    tail=[r for r in rows if lo<float(r['t'])<=hi]
    if not tail: continue
    m=lambda k: sum(float(r[k]) for r in tail)/len(tail)
    h=m('surface')
    print(d, lo,hi,'surface %.4f'%h, 'p05 %+.4f'%(m('p_depth_0.05')/(9810*(h-0.05))-1), 'p02 %+.4f'%(m('p_depth_0.08')/(9810*(h-0.02))-1), 'head %+.4f'%((m('p_depth_0.08')-m('p_depth_0.05'))/(9810*0.03)-1), 'floor %+.4f'%(m('p_floor')/981-1), 'ke %.2e'%m('kinetic_energy'), 'derr %.4f'%m('density_error'))
print('pen', max(float(r['penetration']) for r in rows), 'ke max %.2e'%max(float(r['kinetic_energy']) for r in rows))
