"""Keyboard shortcuts of the labelling panel.

viser 1.1.1 has no key-event API. A small script in an ``add_html`` element (run through an
``<img onerror>`` because viser inserts the HTML without running <script> tags) maps keys to the
panel's buttons in the browser: Delete = Delete, Ctrl+Z = Undo, Ctrl+Y / Ctrl+Shift+Z = Redo,
I = Ignore, U = Unignore, N = toggle "Add box on click", F = Fit to points, K = Keyframe on / off,
] / [ = Copy to next / previous frame, Esc = Deselect. Keys typed into an input field are left alone.
"""

from __future__ import annotations

__all__ = ["SHORTCUTS_HTML"]

_KEYMAP = {"Delete": "Delete", "z": "Undo", "y": "Redo", "Z": "Redo", "i": "Ignore", "u": "Unignore",
           "n": "Add box on click", "f": "Fit to points", "k": "Keyframe on / off", "]": "Copy to next frame",
           "[": "Copy to previous frame", "Escape": "Deselect"}
SHORTCUTS_HTML = (
    '<div style="font-size:0.8em;opacity:0.8">Keys: Del delete · Ctrl+Z undo · Ctrl+Y redo · I ignore · '
    'U unignore · N add mode · F fit · K keyframe · ] / [ copy to next / previous frame · Esc deselect</div>'
    '<img src="data:," style="display:none" onerror="'
    "if(!window.__rvKeys){window.__rvKeys=1;document.addEventListener('keydown',function(e){"
    "var t=e.target;if(t&&(t.tagName==='INPUT'||t.tagName==='TEXTAREA'||t.isContentEditable))return;"
    "var k=e.key,name=null,ctl=e.ctrlKey||e.metaKey;"
    "if(k==='Delete')name='Delete';else if(ctl&&(k==='z'||k==='Z'))name=e.shiftKey?'Redo':'Undo';"
    "else if(ctl&&k==='y')name='Redo';else if(!ctl&&(k==='i'||k==='I'))name='Ignore';"
    "else if(!ctl&&(k==='u'||k==='U'))name='Unignore';else if(k==='Escape')name='Deselect';"
    "else if(!ctl&&(k==='f'||k==='F'))name='Fit to points';else if(!ctl&&(k==='k'||k==='K'))name='Keyframe on / off';"
    "else if(!ctl&&k===']')name='Copy to next frame';else if(!ctl&&k==='[')name='Copy to previous frame';"
    "else if(!ctl&&(k==='n'||k==='N')){var c=[...document.querySelectorAll('label')].find(l=>l.textContent"
    ".trim()==='Add box on click');if(c){c.click();e.preventDefault();}return;}"
    "if(!name)return;var b=[...document.querySelectorAll('button')].find(b=>b.textContent.trim()===name);"
    "if(b){b.click();e.preventDefault();}});}"
    '">'
)
