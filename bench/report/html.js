// The HTML report's behaviour (bench/report/html.py inlines this file into the page):
// sortable tables, the heat map, SVG small multiples with hover, the image comparison.
(function(){
'use strict';
const DATA = JSON.parse(document.getElementById('nvs-data').textContent);
const tip = document.getElementById('nvs-tip');
// A cell's number: the first one in its text (thousands separators and the minus sign read);
// NaN for text. Empty, 'nan' and dash cells are missing: they sort last either way.
function num(s){const m=String(s).replace(/(\d),(?=\d{3})/g,'$1').replace(/[−–]/g,'-')
  .match(/-?\d+(\.\d+)?(e[-+]?\d+)?/i); return m?parseFloat(m[0]):NaN;}
function missing(v){ return /^(|nan|n\/a|-|–|—)$/i.test(v); }
function sortBy(table, col, th){
  const dir = th.dataset.sort === 'asc' ? 'desc' : 'asc';
  table.querySelectorAll('th').forEach(h => delete h.dataset.sort);
  th.dataset.sort = dir;
  const body = table.tBodies[0], rows = Array.from(body.rows);
  const vals = rows.map(r => r.cells[col] ? r.cells[col].textContent.trim() : '');
  const numeric = vals.every(v => missing(v) || !isNaN(num(v)));
  const idx = rows.map((r,i) => i);
  idx.sort((a,b) => {
    const x = vals[a], y = vals[b];
    if (missing(x) || missing(y)) return (missing(x) - missing(y)) || a - b;
    const c = numeric ? num(x) - num(y) : x.localeCompare(y);
    return (dir === 'asc' ? c : -c) || a - b;
  });
  idx.forEach(i => body.appendChild(rows[i]));
}
document.querySelectorAll('table.sortable').forEach(t => {
  t.querySelectorAll('th').forEach((th, col) => th.addEventListener('click', () => sortBy(t, col, th)));
});
function showTip(ev, text){ tip.textContent = text; tip.style.display = 'block';
  tip.style.left = (ev.clientX + 12) + 'px'; tip.style.top = (ev.clientY + 12) + 'px'; }
function hideTip(){ tip.style.display = 'none'; }
const SVGNS = 'http://www.w3.org/2000/svg';
function el(tag, attrs, parent){ const e = document.createElementNS(SVGNS, tag);
  for (const k in attrs) e.setAttribute(k, attrs[k]); if (parent) parent.appendChild(e); return e; }
function heat(div, d){
  if (!d.heat.length){ div.textContent = 'No heat map (one integrator, or a colour-budget sweep).'; return; }
  const lo = Math.min(-1, ...d.heat.map(h => h.delta));
  const t = document.createElement('table'); t.className = 'sortable';
  const integs = d.integrators;
  t.innerHTML = '<thead><tr><th>field</th>' + integs.map(i => '<th>'+i+'</th>').join('') + '</tr></thead>';
  const tb = document.createElement('tbody'); t.appendChild(tb);
  d.fields.forEach(f => {
    const tr = document.createElement('tr'); tr.innerHTML = '<td>'+f+'</td>';
    integs.forEach(i => {
      const td = document.createElement('td'); const h = d.heat.find(x => x.field===f && x.integrator===i);
      if (h){ const a = Math.min(1, h.delta / lo);
        td.style.background = 'rgba(68,1,84,' + (0.08 + 0.8*a).toFixed(3) + ')';
        if (a > 0.5) td.style.color = '#fff';
        td.textContent = h.psnr.toFixed(2) + (h.best ? ' ★' : ' (' + (h.delta>=0?'+':'') + h.delta.toFixed(2) + ')' + (h.tie?' ≈':''));
        td.title = f + ' / ' + i + ': ' + h.psnr.toFixed(2) + ' dB, Δ ' + h.delta.toFixed(2); }
      tr.appendChild(td); });
    tb.appendChild(tr); });
  div.appendChild(t);
  t.querySelectorAll('th').forEach((th, col) => th.addEventListener('click', () => sortBy(t, col, th)));
}
function curves(div, legend, d){
  if (!d.curves.length){ div.textContent = 'No anytime curves in these records.'; return; }
  d.integrators.forEach(i => { const s = document.createElement('span');
    s.innerHTML = '<i style="background:'+d.colours[i]+'"></i>' + i; legend.appendChild(s); });
  const xs = [], ys = [];
  d.curves.forEach(c => c.pts.forEach(p => { xs.push(Math.log10(p[0])); ys.push(p[1]); }));
  const x0 = Math.floor(Math.min(...xs)*2)/2, x1 = Math.ceil(Math.max(...xs)*2)/2;
  const y0 = Math.floor(Math.min(...ys)), y1 = Math.ceil(Math.max(...ys));
  const W = 360, H = 230, L = 38, R = 8, T = 20, B = 30;
  const X = v => L + (Math.log10(v) - x0) / (x1 - x0 || 1) * (W - L - R);
  const Y = v => H - B - (v - y0) / (y1 - y0 || 1) * (H - T - B);
  d.fields.forEach(f => {
    const svg = el('svg', {width: W, height: H, 'data-field': f}, div);
    el('text', {x: W/2, y: 14, 'text-anchor': 'middle', 'font-size': 12}, svg).textContent = f;
    for (let e = Math.ceil(x0); e <= x1; e++){
      el('line', {x1: X(10**e), x2: X(10**e), y1: T, y2: H-B, stroke: '#eee'}, svg);
      el('text', {x: X(10**e), y: H-B+13, 'text-anchor': 'middle', 'font-size': 10}, svg).textContent = (10**e) >= 1 ? String(10**e) : (10**e).toPrecision(1);
    }
    const step = Math.max(1, Math.round((y1 - y0) / 5));
    for (let v = y0; v <= y1; v += step){
      el('line', {x1: L, x2: W-R, y1: Y(v), y2: Y(v), stroke: '#eee'}, svg);
      el('text', {x: L-4, y: Y(v)+3, 'text-anchor': 'end', 'font-size': 10}, svg).textContent = v;
    }
    el('rect', {x: L, y: T, width: W-L-R, height: H-T-B, fill: 'none', stroke: '#999'}, svg);
    el('text', {x: (L+W-R)/2, y: H-4, 'text-anchor': 'middle', 'font-size': 10}, svg).textContent = 'train s (log)';
    d.curves.filter(c => c.field === f).forEach(c => {
      const col = d.colours[c.integrator];
      el('polyline', {points: c.pts.map(p => X(p[0]).toFixed(1)+','+Y(p[1]).toFixed(1)).join(' '),
        fill: 'none', stroke: col, 'stroke-width': 1.5}, svg);
      c.pts.forEach(p => { const pt = el('circle', {cx: X(p[0]), cy: Y(p[1]), r: 3, fill: col,
          class: 'pt', 'data-cell': f + ' / ' + c.label}, svg);
        const text = f + ' / ' + c.label + ' (seed ' + c.seed + '): ' + p[0].toPrecision(3) + ' s, ' + p[1].toFixed(2) + ' dB';
        pt.addEventListener('mouseenter', ev => { pt.setAttribute('r', 5); showTip(ev, text); });
        pt.addEventListener('mousemove', ev => showTip(ev, text));
        pt.addEventListener('mouseleave', () => { pt.setAttribute('r', 3); hideTip(); }); });
    });
  });
}
function compare(div, d){
  if (!d.cells.length){ div.textContent = 'No saved renders to compare.'; return; }
  const a = div.querySelector('.cmp-a'), b = div.querySelector('.cmp-b'), v = div.querySelector('.cmp-view');
  d.cells.forEach((c, k) => { a.add(new Option(c.name, k)); b.add(new Option(c.name, k)); });
  d.gt.forEach((g, k) => v.add(new Option('test view ' + k, k)));
  b.value = d.cells.length > 1 ? 1 : 0;
  const ia = div.querySelector('.cmp-img-a'), ib = div.querySelector('.cmp-img-b'), ig = div.querySelector('.cmp-img-gt');
  const clip = div.querySelector('.cmp-clip'), line = div.querySelector('.cmp-line'), sl = div.querySelector('.cmp-slider');
  const cap = div.querySelector('.cmp-caption');
  function fmt(c, k){ const p = c.view_psnr[k]; return c.name + ': ' + (p == null ? '' : p.toFixed(2) + ' dB this view, ')
    + (c.psnr == null ? '' : c.psnr.toFixed(2) + ' dB mean') + (c.lpips == null ? '' : ', LPIPS ' + c.lpips.toFixed(4)); }
  function update(){
    const ca = d.cells[+a.value], cb = d.cells[+b.value], k = +v.value;
    ia.src = ca.views[k]; ib.src = cb.views[k]; ig.src = d.gt[k];
    clip.style.width = sl.value + '%'; line.style.left = sl.value + '%';
    cap.textContent = 'A = ' + fmt(ca, k) + ' | B = ' + fmt(cb, k);
    div.dataset.shown = ca.name + ' | ' + cb.name + ' | ' + k;
  }
  [a, b, v].forEach(s => s.addEventListener('change', update));
  sl.addEventListener('input', update);
  update();
}
document.querySelectorAll('.nvs-scene').forEach(div => {
  const d = DATA[+div.dataset.k];
  heat(div.querySelector('.heat'), d);
  curves(div.querySelector('.curves'), div.querySelector('.legend'), d);
  compare(div.querySelector('.compare'), d);
});
document.body.dataset.ready = '1';
})();
