//! COLLADA (`.dae`), the mesh format of most ROS description packages' visuals and of some of
//! their collision meshes: the triangles of every geometry the visual scene instantiates, placed
//! by its nodes' transforms, with each triangle's diffuse colour where its material gives one.
//!
//! What ROS's own loaders do (RViz and MoveIt through assimp) is what covsim does:
//! - `<asset><unit meter="…">` scales the file to metres;
//! - `<up_axis>` is ignored: those loaders reset the root transform assimp adds for it, so a
//!   Y_UP file is placed as its coordinates say, as it is in RViz;
//! - node transforms (`matrix`, `translate`, `rotate`, `scale`, nested nodes) are applied;
//! - `triangles`, `polylist` and `polygons` are read, polygons fanned into triangles; lines and
//!   strips carry no surface a collision check needs and are skipped.
//!
//! The parse is a small element tree over quick-xml's events (the XML reader urdf-rs brings).

use std::collections::HashMap;

use nalgebra::{Matrix4, Point3, Rotation3, Unit, Vector3};
use quick_xml::events::Event;

use super::{ParseError, RawMesh};

/// Elements nested deeper than this are refused (the tree is walked recursively).
const MAX_DEPTH: usize = 256;
/// Triangles a document may place in all (instances multiply a geometry's): beyond, it is refused
/// rather than allowed to fill the memory.
const MAX_TRIANGLES: usize = 20_000_000;

/// The triangles of a COLLADA file in metres, with the diffuse colour (linear RGBA) of each
/// where its material has one.
#[derive(Debug, Clone, PartialEq)]
pub struct ColladaMesh {
    /// Vertices, metres.
    pub vertices: Vec<Point3<f64>>,
    /// Triangles as vertex indices.
    pub faces: Vec<[u32; 3]>,
    /// One per face: its material's diffuse colour, if any.
    pub face_colors: Vec<Option<[f32; 4]>>,
}

/// One XML element: local name, attributes, text and children.
#[derive(Debug, Default)]
struct Element {
    name: String,
    attributes: Vec<(String, String)>,
    text: String,
    children: Vec<Element>,
}

impl Element {
    fn attribute(&self, key: &str) -> Option<&str> {
        self.attributes.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }

    fn child(&self, name: &str) -> Option<&Element> {
        self.children.iter().find(|c| c.name == name)
    }

    fn children_named<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a Element> + 'a {
        self.children.iter().filter(move |c| c.name == name)
    }

    /// Every element of this name at any depth below this one, in document order.
    fn descendants<'a>(&'a self, name: &str, out: &mut Vec<&'a Element>) {
        for c in &self.children {
            if c.name == name {
                out.push(c);
            }
            c.descendants(name, out);
        }
    }
}

fn local(name: &[u8]) -> String {
    let name = String::from_utf8_lossy(name);
    name.rsplit(':').next().unwrap_or_default().to_string()
}

/// The element tree of an XML document.
fn parse_tree(text: &str) -> Result<Element, ParseError> {
    let mut reader = quick_xml::Reader::from_str(text);
    let mut stack: Vec<Element> = vec![Element::default()];
    let open = |e: &quick_xml::events::BytesStart| -> Result<Element, ParseError> {
        let mut attributes = Vec::new();
        for a in e.attributes() {
            let a = a.map_err(|err| ParseError::new(format!("invalid XML attribute: {err}")))?;
            let value = a.unescape_value().map_err(|err| ParseError::new(format!("invalid XML attribute: {err}")))?;
            attributes.push((local(a.key.as_ref()), value.into_owned()));
        }
        Ok(Element {
            name: local(e.name().as_ref()),
            attributes,
            ..Element::default()
        })
    };
    loop {
        let at = reader.buffer_position();
        let event = reader.read_event().map_err(|e| ParseError::new(format!("invalid XML at byte {at}: {e}")))?;
        match event {
            Event::Start(e) => {
                if stack.len() > MAX_DEPTH {
                    return Err(ParseError::new(format!("XML nested deeper than {MAX_DEPTH} elements")));
                }
                stack.push(open(&e)?)
            }
            Event::Empty(e) => {
                let element = open(&e)?;
                stack.last_mut().expect("the document element").children.push(element);
            }
            Event::End(_) => {
                let done = stack.pop().expect("an open element");
                match stack.last_mut() {
                    Some(parent) => parent.children.push(done),
                    None => return Err(ParseError::new("invalid XML: a closing tag without its opening one")),
                }
            }
            Event::Text(t) => {
                let t = t.decode().map_err(|e| ParseError::new(format!("invalid XML text: {e}")))?;
                stack.last_mut().expect("the document element").text.push_str(&t);
            }
            Event::CData(t) => stack.last_mut().expect("the document element").text.push_str(&String::from_utf8_lossy(&t)),
            Event::Eof => break,
            _ => {}
        }
    }
    if stack.len() != 1 {
        return Err(ParseError::new(format!("invalid XML: <{}> is not closed", stack.last().map_or("", |e| e.name.as_str()))));
    }
    Ok(stack.pop().expect("the document element"))
}

fn numbers<T: std::str::FromStr>(element: &Element, what: &str) -> Result<Vec<T>, ParseError> {
    element
        .text
        .split_ascii_whitespace()
        .map(|s| s.parse::<T>().map_err(|_| ParseError::new(format!("<{what}>: '{s}' is not a number"))))
        .collect()
}

/// The id an `#id` reference names.
fn reference(url: &str) -> &str {
    url.strip_prefix('#').unwrap_or(url)
}

/// A node's own transform: its transform elements composed in document order.
fn node_transform(node: &Element) -> Result<Matrix4<f64>, ParseError> {
    let mut m = Matrix4::identity();
    for c in &node.children {
        let v: Vec<f64> = match c.name.as_str() {
            "matrix" | "translate" | "rotate" | "scale" => numbers(c, &c.name)?,
            _ => continue,
        };
        let need = match c.name.as_str() {
            "matrix" => 16,
            "rotate" => 4,
            _ => 3,
        };
        if v.len() != need {
            return Err(ParseError::new(format!("<{}> of node '{}' has {} numbers, not {need}", c.name, node.attribute("id").unwrap_or(""), v.len())));
        }
        let step = match c.name.as_str() {
            // COLLADA matrices are written row by row.
            "matrix" => Matrix4::from_row_slice(&v),
            "translate" => Matrix4::new_translation(&Vector3::new(v[0], v[1], v[2])),
            "rotate" => {
                let axis = Vector3::new(v[0], v[1], v[2]);
                if axis.norm() == 0.0 {
                    Matrix4::identity()
                } else {
                    Rotation3::from_axis_angle(&Unit::new_normalize(axis), v[3].to_radians()).to_homogeneous()
                }
            }
            _ => Matrix4::new_nonuniform_scaling(&Vector3::new(v[0], v[1], v[2])),
        };
        m *= step;
    }
    Ok(m)
}

/// The document's indexes: elements by id.
struct Library<'a> {
    by_id: HashMap<&'a str, &'a Element>,
}

impl<'a> Library<'a> {
    fn new(root: &'a Element) -> Self {
        fn walk<'a>(e: &'a Element, by_id: &mut HashMap<&'a str, &'a Element>) {
            if let Some(id) = e.attribute("id") {
                by_id.entry(id).or_insert(e);
            }
            for c in &e.children {
                walk(c, by_id);
            }
        }
        let mut by_id = HashMap::new();
        walk(root, &mut by_id);
        Self { by_id }
    }

    fn get(&self, url: &str) -> Option<&'a Element> {
        self.by_id.get(reference(url)).copied()
    }

    /// The diffuse colour of the material `url` names (material → effect → diffuse colour).
    fn diffuse(&self, material_url: &str) -> Option<[f32; 4]> {
        let material = self.get(material_url)?;
        let effect = self.get(material.child("instance_effect")?.attribute("url")?)?;
        let mut diffuse = Vec::new();
        effect.descendants("diffuse", &mut diffuse);
        let color = diffuse.first()?.child("color")?;
        let v: Vec<f32> = numbers(color, "color").ok()?;
        (v.len() >= 3).then(|| [v[0], v[1], v[2], v.get(3).copied().unwrap_or(1.0)])
    }
}

/// Appends the triangles of geometry `geometry`, transformed by `to_root`, to `out`, with the
/// colours its material symbols bind to in `bindings`.
fn add_geometry(
    library: &Library,
    geometry: &Element,
    to_root: &Matrix4<f64>,
    bindings: &HashMap<String, Option<[f32; 4]>>,
    out: &mut ColladaMesh,
) -> Result<(), ParseError> {
    let id = geometry.attribute("id").unwrap_or("");
    let Some(mesh) = geometry.child("mesh") else {
        return Ok(());
    };
    let source_values = |url: &str| -> Result<(Vec<f64>, usize), ParseError> {
        let source = library.get(url).ok_or_else(|| ParseError::new(format!("geometry '{id}': no source '{url}'")))?;
        let array = source.child("float_array").ok_or_else(|| ParseError::new(format!("geometry '{id}': source '{url}' has no <float_array>")))?;
        let stride = source
            .child("technique_common")
            .and_then(|t| t.child("accessor"))
            .and_then(|a| a.attribute("stride"))
            .and_then(|s| s.parse::<usize>().ok())
            .unwrap_or(3);
        Ok((numbers(array, "float_array")?, stride.max(1)))
    };
    // The positions: a <vertices> element's POSITION input.
    let positions_of = |vertices_url: &str| -> Result<(Vec<f64>, usize), ParseError> {
        let vertices = library.get(vertices_url).ok_or_else(|| ParseError::new(format!("geometry '{id}': no vertices '{vertices_url}'")))?;
        let input = vertices
            .children_named("input")
            .find(|i| i.attribute("semantic") == Some("POSITION"))
            .and_then(|i| i.attribute("source"))
            .ok_or_else(|| ParseError::new(format!("geometry '{id}': vertices '{vertices_url}' have no POSITION input")))?;
        source_values(input)
    };
    for primitive in &mesh.children {
        let kind = primitive.name.as_str();
        if !matches!(kind, "triangles" | "polylist" | "polygons") {
            continue;
        }
        let inputs: Vec<&Element> = primitive.children_named("input").collect();
        // An index tuple holds one index per distinct offset, so no offset reaches the inputs' count.
        let offsets: Vec<usize> = inputs.iter().filter_map(|i| i.attribute("offset")?.parse::<usize>().ok()).collect();
        if let Some(bad) = offsets.iter().find(|&&o| o >= inputs.len()) {
            return Err(ParseError::new(format!("geometry '{id}': a <{kind}> input at offset {bad} of {} inputs", inputs.len())));
        }
        let stride = offsets.iter().max().map_or(1, |m| m + 1);
        let Some(vertex_input) = inputs.iter().find(|i| i.attribute("semantic") == Some("VERTEX")) else {
            return Err(ParseError::new(format!("geometry '{id}': a <{kind}> without a VERTEX input")));
        };
        let offset: usize = vertex_input.attribute("offset").and_then(|o| o.parse().ok()).unwrap_or(0);
        let (positions, pstride) = positions_of(vertex_input.attribute("source").unwrap_or(""))?;
        if pstride < 3 {
            return Err(ParseError::new(format!("geometry '{id}': positions of stride {pstride}")));
        }
        let color = primitive.attribute("material").and_then(|m| bindings.get(m).copied().flatten());
        // Polygons as lists of position indices.
        let mut polygons: Vec<Vec<usize>> = Vec::new();
        let corner = |p: &[usize], k: usize| p[k * stride + offset];
        match kind {
            "triangles" => {
                let p: Vec<usize> = primitive.child("p").map(|p| numbers(p, "p")).transpose()?.unwrap_or_default();
                polygons.extend((0..p.len() / (3 * stride)).map(|t| (0..3).map(|k| corner(&p, 3 * t + k)).collect()));
            }
            "polylist" => {
                let p: Vec<usize> = primitive.child("p").map(|p| numbers(p, "p")).transpose()?.unwrap_or_default();
                let counts: Vec<usize> = primitive.child("vcount").map(|v| numbers(v, "vcount")).transpose()?.unwrap_or_default();
                let mut at = 0usize;
                for n in counts {
                    if at.checked_add(n).and_then(|end| end.checked_mul(stride)).is_none_or(|end| end > p.len()) {
                        return Err(ParseError::new(format!("geometry '{id}': <vcount> asks for more indices than <p> holds")));
                    }
                    polygons.push((0..n).map(|k| corner(&p, at + k)).collect());
                    at += n;
                }
            }
            _ => {
                for p in primitive.children_named("p") {
                    let p: Vec<usize> = numbers(p, "p")?;
                    polygons.push((0..p.len() / stride).map(|k| corner(&p, k)).collect());
                }
            }
        }
        let count = positions.len() / pstride;
        let base = out.vertices.len();
        for k in 0..count {
            let p = Point3::new(positions[k * pstride], positions[k * pstride + 1], positions[k * pstride + 2]);
            out.vertices.push(Point3::from_homogeneous(to_root * p.to_homogeneous()).unwrap_or(p));
        }
        // A mirroring transform flips the winding; flip it back so outward stays outward.
        let mirrored = to_root.fixed_view::<3, 3>(0, 0).determinant() < 0.0;
        for polygon in polygons {
            if out.faces.len() + polygon.len() > MAX_TRIANGLES {
                return Err(ParseError::new(format!("more than {MAX_TRIANGLES} triangles (nodes instancing each other many times?)")));
            }
            if let Some(&bad) = polygon.iter().find(|&&i| i >= count) {
                return Err(ParseError::new(format!("geometry '{id}': index {bad} past its {count} positions")));
            }
            for k in 1..polygon.len().saturating_sub(1) {
                let (a, b, c) = (polygon[0], polygon[k], polygon[k + 1]);
                let (b, c) = if mirrored { (c, b) } else { (b, c) };
                out.faces.push([a, b, c].map(|i| (base + i) as u32));
                out.face_colors.push(color);
            }
        }
    }
    Ok(())
}

/// Walks `node` and its children, adding the geometries they instantiate.
fn add_node(library: &Library, node: &Element, parent: &Matrix4<f64>, out: &mut ColladaMesh, depth: usize) -> Result<(), ParseError> {
    if depth > 64 {
        return Err(ParseError::new("nodes nested more than 64 deep (a node instantiating itself?)"));
    }
    let to_root = parent * node_transform(node)?;
    for c in &node.children {
        match c.name.as_str() {
            "instance_geometry" => {
                let url = c.attribute("url").unwrap_or("");
                let geometry = library.get(url).ok_or_else(|| ParseError::new(format!("node '{}': no geometry '{url}'", node.attribute("id").unwrap_or(""))))?;
                let mut bindings = HashMap::new();
                let mut materials = Vec::new();
                c.descendants("instance_material", &mut materials);
                for m in materials {
                    if let (Some(symbol), Some(target)) = (m.attribute("symbol"), m.attribute("target")) {
                        bindings.insert(symbol.to_string(), library.diffuse(target));
                    }
                }
                add_geometry(library, geometry, &to_root, &bindings, out)?;
            }
            "instance_node" => {
                let url = c.attribute("url").unwrap_or("");
                let target = library.get(url).ok_or_else(|| ParseError::new(format!("node '{}': no node '{url}'", node.attribute("id").unwrap_or(""))))?;
                add_node(library, target, &to_root, out, depth + 1)?;
            }
            "node" => add_node(library, c, &to_root, out, depth + 1)?,
            _ => {}
        }
    }
    Ok(())
}

/// The triangles of the COLLADA document `bytes`, in metres.
pub(super) fn parse_collada(bytes: &[u8]) -> Result<ColladaMesh, ParseError> {
    let text = std::str::from_utf8(bytes).map_err(|e| ParseError::new(format!("not UTF-8 text: {e}")))?;
    let document = parse_tree(text)?;
    let root = document
        .children
        .iter()
        .find(|c| c.name == "COLLADA")
        .ok_or_else(|| ParseError::new("not a COLLADA document (no <COLLADA> element)"))?;
    let library = Library::new(root);
    let metres = root
        .child("asset")
        .and_then(|a| a.child("unit"))
        .and_then(|u| u.attribute("meter"))
        .map(|m| {
            m.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v > 0.0)
                .ok_or_else(|| ParseError::new(format!("<unit meter=\"{m}\"> is not a positive number")))
        })
        .transpose()?
        .unwrap_or(1.0);
    let mut out = ColladaMesh {
        vertices: Vec::new(),
        faces: Vec::new(),
        face_colors: Vec::new(),
    };
    let scale = Matrix4::new_scaling(metres);
    // The scene the document instantiates, else its first visual scene, else every geometry.
    let scene = root
        .child("scene")
        .and_then(|s| s.child("instance_visual_scene"))
        .and_then(|i| library.get(i.attribute("url")?))
        .or_else(|| root.child("library_visual_scenes").and_then(|l| l.child("visual_scene")));
    match scene {
        Some(scene) => {
            for node in scene.children_named("node") {
                add_node(&library, node, &scale, &mut out, 0)?;
            }
        }
        None => {
            for geometry in root.child("library_geometries").into_iter().flat_map(|l| l.children_named("geometry")) {
                add_geometry(&library, geometry, &scale, &HashMap::new(), &mut out)?;
            }
        }
    }
    if out.faces.is_empty() {
        return Err(ParseError::new("no triangles (the scene instantiates no <triangles>, <polylist> or <polygons>)"));
    }
    if let Some(bad) = out.vertices.iter().find(|p| !p.coords.iter().all(|c| c.is_finite())) {
        return Err(ParseError::new(format!("a vertex that is not finite: {bad}")));
    }
    Ok(out)
}

/// [`parse_collada`] as a format reader (metres; colours dropped).
pub(super) fn parse(bytes: &[u8]) -> Result<RawMesh, ParseError> {
    let mesh = parse_collada(bytes)?;
    Ok(RawMesh {
        vertices: mesh.vertices,
        faces: mesh.faces.iter().map(|f| f.map(u64::from)).collect(),
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A COLLADA cube of edge `size` (file units) as 6 quads in a `polylist`, red, under a node
    /// translated by `offset`, in a file of `unit_m` metres per unit.
    pub(crate) fn cube_dae(size: f64, offset: [f64; 3], unit_m: f64) -> String {
        let corners: Vec<String> = (0..8)
            .map(|i| format!("{} {} {}", (i & 1) as f64 * size, ((i >> 1) & 1) as f64 * size, ((i >> 2) & 1) as f64 * size))
            .collect();
        // Outward quads of the corners (bit 0 = x, bit 1 = y, bit 2 = z).
        let quads = "0 2 3 1  4 5 7 6  0 1 5 4  2 6 7 3  0 4 6 2  1 3 7 5";
        format!(
            r##"<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="unit" meter="{unit_m}"/><up_axis>Z_UP</up_axis></asset>
  <library_effects><effect id="red-fx"><profile_COMMON><technique sid="common"><phong>
    <diffuse><color>0.8 0.1 0.1 1</color></diffuse></phong></technique></profile_COMMON></effect></library_effects>
  <library_materials><material id="red" name="red"><instance_effect url="#red-fx"/></material></library_materials>
  <library_geometries><geometry id="cube"><mesh>
    <source id="cube-pos"><float_array id="cube-pos-array" count="24">{}</float_array>
      <technique_common><accessor source="#cube-pos-array" count="8" stride="3"/></technique_common></source>
    <vertices id="cube-vtx"><input semantic="POSITION" source="#cube-pos"/></vertices>
    <polylist material="paint" count="6"><input semantic="VERTEX" source="#cube-vtx" offset="0"/>
      <vcount>4 4 4 4 4 4</vcount><p>{quads}</p></polylist>
  </mesh></geometry></library_geometries>
  <library_visual_scenes><visual_scene id="scene"><node id="base"><translate>{} {} {}</translate>
    <instance_geometry url="#cube"><bind_material><technique_common>
      <instance_material symbol="paint" target="#red"/></technique_common></bind_material></instance_geometry>
  </node></visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#scene"/></scene>
</COLLADA>"##,
            corners.join(" "),
            offset[0],
            offset[1],
            offset[2]
        )
    }

    #[test]
    fn a_cube_in_millimetres_is_read_in_metres_placed_by_its_node_with_its_colour() {
        let mesh = parse_collada(cube_dae(100.0, [50.0, 0.0, -20.0], 0.001).as_bytes()).unwrap();
        assert_eq!((mesh.vertices.len(), mesh.faces.len()), (8, 12));
        let (lo, hi) = mesh.vertices.iter().fold(([f64::MAX; 3], [f64::MIN; 3]), |(lo, hi), p| {
            ([lo[0].min(p.x), lo[1].min(p.y), lo[2].min(p.z)], [hi[0].max(p.x), hi[1].max(p.y), hi[2].max(p.z)])
        });
        let want_lo = [0.05, 0.0, -0.02];
        for k in 0..3 {
            assert!((lo[k] - want_lo[k]).abs() < 1e-12 && (hi[k] - lo[k] - 0.1).abs() < 1e-12, "{lo:?} {hi:?}");
        }
        assert!(mesh.face_colors.iter().all(|c| *c == Some([0.8, 0.1, 0.1, 1.0])));
        // Outward winding: the enclosed volume is positive (divergence theorem).
        let volume: f64 = mesh
            .faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| mesh.vertices[i as usize].coords);
                a.dot(&b.cross(&c)) / 6.0
            })
            .sum();
        assert!((volume - 1e-3).abs() < 1e-12, "{volume}");
    }

    #[test]
    fn broken_documents_are_named_not_panicked_on() {
        for (text, says) in [
            ("<COLLADA><library_geometries>", "not closed"),
            ("<mesh/>", "not a COLLADA document"),
            ("<COLLADA></COLLADA>", "no triangles"),
            (r##"<COLLADA><library_visual_scenes><visual_scene id="s"><node><instance_geometry url="#nope"/></node></visual_scene></library_visual_scenes></COLLADA>"##, "no geometry '#nope'"),
        ] {
            let e = parse_collada(text.as_bytes()).unwrap_err();
            assert!(e.message.contains(says), "{text}: {}", e.message);
        }
        let bad_index = cube_dae(1.0, [0.0; 3], 1.0).replace("<p>0 2 3 1", "<p>0 2 3 9");
        assert!(parse_collada(bad_index.as_bytes()).unwrap_err().message.contains("index 9"));
        let cube = cube_dae(1.0, [0.0; 3], 1.0);
        for (hostile, says) in [
            (cube.replace(r#"offset="0""#, r#"offset="18446744073709551615""#), "offset"),
            (cube.replace("<vcount>4 4", "<vcount>9223372036854775808 4"), "more indices"),
            (cube.replace(r#"meter="1""#, r#"meter="-1""#), "positive"),
            (cube.replace("0 0 0 1 0 0", "0 0 0 NaN 0 0"), "not finite"),
            (format!("{}{}", "<a>".repeat(300), "</a>".repeat(300)), "nested deeper"),
        ] {
            let e = parse_collada(hostile.as_bytes()).unwrap_err();
            assert!(e.message.contains(says), "{says}: {}", e.message);
        }
    }
}
