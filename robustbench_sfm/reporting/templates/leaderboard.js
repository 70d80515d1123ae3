function sortTable(table, col, desc) {
  const body = table.tBodies[0];
  const rows = Array.from(body.rows);
  const key = r => { const c = r.cells[col]; const v = c.getAttribute('data-v');
    return v === null || v === '' ? null : (isNaN(+v) ? v : +v); };
  rows.sort((a, b) => { const x = key(a), y = key(b);
    if (x === null) return 1; if (y === null) return -1;
    const o = (typeof x === 'number' && typeof y === 'number') ? x - y : String(x).localeCompare(String(y));
    return desc ? -o : o; });
  rows.forEach(r => body.appendChild(r));
  Array.from(table.tHead.rows[0].cells).forEach((th, i) => {
    th.classList.remove('sorted-asc', 'sorted-desc');
    if (i === col) th.classList.add(desc ? 'sorted-desc' : 'sorted-asc'); });
  table.setAttribute('data-sorted', table.tHead.rows[0].cells[col].getAttribute('data-col') + (desc ? '-desc' : ''));
}
document.querySelectorAll('table.sortable').forEach(table => {
  Array.from(table.tHead.rows[0].cells).forEach((th, i) => th.addEventListener('click', () =>
    sortTable(table, i, th.classList.contains('sorted-asc'))));
});
const m = location.hash.match(/sort=([^&]+)/);
if (m) { let col = decodeURIComponent(m[1]), desc = col.endsWith('-desc'); if (desc) col = col.slice(0, -5);
  document.querySelectorAll('table.sortable').forEach(t => {
    const i = Array.from(t.tHead.rows[0].cells).findIndex(th => th.getAttribute('data-col') === col);
    if (i >= 0) sortTable(t, i, desc); }); }
