"""g2o texts that every reader of the file must read as the line reader does."""

from __future__ import annotations

V = 'VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n'
E = 'EDGE_SE2 0 1 1 0 0 10 0 0 10 0 100\n'
SE3 = (
    'VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nVERTEX_SE3:QUAT 1 1 0 0 0 0 0 1\n'
    'EDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1 ' + ' '.join(['1', '0', '0', '0', '0', '0'] * 3 + ['1'] * 3)
)
#: Plain files of unusual layout: comments, CRLF and tabs, FIX lines, edges only, SE(3).
PLAIN = {
    'comments and blank lines': f'# head\n\n{V}\n# mid\n{E}# tail',
    'trailing comments': 'VERTEX_SE2 0 0 0 0 # a\nVERTEX_SE2 1 1 0 0#b\n' + E,
    'CRLF and tabs': (V + E).replace('\n', '\r\n').replace(' ', '\t'),
    'interleaved, FIX': 'VERTEX_SE2 5 0 0 0\n' + E.replace('0 1', '5 9') + 'FIX 9 5\n'
    'VERTEX_SE2 9 1 0 0\nFIX 9\n',
    'edges only': E + E.replace('0 1', '1 2'),
    'tag in a comment': V + '# EDGE_SE2 lines follow\n' + E,
    'SE3': SE3,
}
