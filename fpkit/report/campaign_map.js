// The report's campaign map (fpkit.report.campaign_map): layers and filters over Leaflet.
(function(){
var D=JSON.parse(document.getElementById('map-data').textContent);
var el=document.getElementById('campaign-map');
var map=L.map(el,{preferCanvas:true,zoomSnap:0.25,attributionControl:false});
var R=L.canvas();
function ll(b,x,y){var A=D.affine[b];return [A[0]+A[1]*x+A[2]*y,A[3]+A[4]*x+A[5]*y];}
var $=function(id){return document.getElementById(id);};
var fb=$('m-building'),ff=$('m-floor'),fp=$('m-part'),f0=$('m-from'),f1=$('m-to');
D.buildings.forEach(function(b){fb.add(new Option(b.id+' '+b.name,b.id));});
var parts={};D.uploads.forEach(function(u){parts[u.p]=1;});
Object.keys(parts).sort().forEach(function(p){fp.add(new Option(p,p));});
var days=D.uploads.map(function(u){return u.t.slice(0,10);}).sort();
if(days.length){f0.value=days[0];f1.value=days[days.length-1];}
function floors(){var keep=ff.value;ff.length=1;var fl={};
 D.buildings.forEach(function(b){if(!fb.value||b.id===fb.value)b.floors.forEach(function(f){fl[f]=1;});});
 Object.keys(fl).map(Number).sort(function(a,b){return a-b;}).forEach(function(f){ff.add(new Option('floor '+f,f));});
 ff.value=fl[keep]?keep:'';}
var outline=L.layerGroup().addTo(map),ups=L.layerGroup().addTo(map),cov=L.layerGroup().addTo(map),
 heat=L.layerGroup().addTo(map);
function esc(s){return String(s).replace(/[&<>"]/g,function(c){return {'&':'&amp;','<':'&lt;','>':'&gt;','"':'&quot;'}[c];});}
function colour(v){var t=Math.max(0,Math.min(1,v/D.prior_sd));
 return 'rgb('+Math.round(40+215*t)+','+Math.round(30+150*t*t)+','+Math.round(90*(1-t)+40)+')';}
function inWindow(day){return (!f0.value||day>=f0.value)&&(!f1.value||day<=f1.value);}
function draw(){
 outline.clearLayers();ups.clearLayers();cov.clearLayers();heat.clearLayers();
 var B=fb.value,F=ff.value===''?null:Number(ff.value),P=fp.value,n=0,m=0,k=0,box=[];
 D.buildings.forEach(function(b){if(B&&b.id!==B)return;
  var ring=b.ring.map(function(p){return ll(b.id,p[0],p[1]);});box=box.concat(ring);
  L.polygon(ring,{renderer:R,color:'#222',weight:1.2,fill:false}).bindTooltip(esc(b.id+': '+b.name)).addTo(outline);});
 if($('m-up').checked)D.uploads.forEach(function(u){
  if((B&&u.b!==B)||(F!==null&&u.f!==F)||(P&&u.p!==P)||!inWindow(u.t.slice(0,10)))return;
  var c=u.ok?'#1f5fa8':'#c0392b',pts=u.xy.map(function(p){return ll(u.b,p[0],p[1]);});
  var tip=esc(u.p)+' · '+u.m+' · '+esc(u.t)+'<br>'+esc(u.b)+' floor '+(u.f===null?'-':u.f)+' · '+
   (u.ok?'valid':'rejected: '+esc(u.why||'?'))+(u.s===null?'':' · score '+u.s);
  var lay=pts.length>1?L.polyline(pts,{renderer:R,color:c,weight:2,opacity:0.8}):
   L.circleMarker(pts[0],{renderer:R,radius:4,color:c,weight:1,fillOpacity:0.7});
  lay.bindTooltip(tip).addTo(ups);n++;});
 var G=D.fingerprints;
 if($('m-cov').checked)for(var i=0;i<G.x.length;i++){
  if((B&&G.b[i]!==B)||(F!==null&&G.f[i]!==F)||(P&&G.p[i]!==P)||!inWindow(G.d[i]))continue;
  L.circleMarker(ll(G.b[i],G.x[i],G.y[i]),{renderer:R,radius:2,color:'#0a8',weight:0,
   fillOpacity:0.6}).addTo(cov);m++;}
 var note=$('m-heatnote');
 if($('m-heat').checked&&B&&F!==null){
  D.heat.forEach(function(h){if(h.b!==B||h.f!==F)return;var s=h.step/2;
   for(var j=0;j<h.x.length;j++){var x=h.x[j],y=h.y[j];
    L.polygon([ll(B,x-s,y-s),ll(B,x+s,y-s),ll(B,x+s,y+s),ll(B,x-s,y+s)],{renderer:R,stroke:false,
     fillColor:colour(h.sd[j]),fillOpacity:0.55}).bindTooltip('posterior sd '+h.sd[j]+' dB').addTo(heat);k++;}});
  note.textContent=k?'heatmap: posterior sd of the radio field given every scored upload of the floor (not filtered by date or participant); prior '+D.prior_sd.toFixed(2)+' dB':'no scored upload on this floor: no heatmap';
 }else note.textContent=$('m-heat').checked?'heatmap: choose a building and a floor':'';
 $('m-status').textContent=n+' uploads, '+m+' fingerprints'+(k?', '+k+' heatmap cells':'')+' drawn';
 el.setAttribute('data-drawn',JSON.stringify({uploads:n,fingerprints:m,cells:k}));
 if(box.length)map.fitBounds(box,{padding:[20,20]});}
fb.addEventListener('change',function(){floors();draw();});
[ff,fp,f0,f1,$('m-up'),$('m-cov'),$('m-heat')].forEach(function(e){e.addEventListener('change',draw);});
floors();draw();
})();
