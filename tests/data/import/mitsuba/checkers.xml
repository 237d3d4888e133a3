<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="3"/></integrator>
    <sensor type="orthographic">
        <transform name="to_world"><scale x="4" y="4" z="1"/><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="48"/>
            <rfilter type="box"/></film>
    </sensor>
    <bsdf type="diffuse" id="checks"><texture type="checkerboard" name="reflectance">
        <rgb name="color0" value="0.9, 0.6, 0.1"/><rgb name="color1" value="0.1, 0.3, 0.8"/>
        <transform name="to_uv"><scale x="1" y="1.5"/><translate x="0.15" y="0.3"/></transform></texture></bsdf>
    <bsdf type="normalmap" id="flat_checks">
        <texture type="bitmap" name="normalmap"><string name="filename" value="textures/flat.png"/><boolean name="raw" value="true"/>
            <string name="filter_type" value="nearest"/></texture>
        <ref id="checks"/>
    </bsdf>
    <shape type="obj"><string name="filename" value="meshes/uvquad.obj"/>
        <transform name="to_world"><scale value="0.9"/><translate x="-3" y="1.1"/></transform><ref id="checks"/></shape>
    <shape type="ply"><string name="filename" value="meshes/uvquad.ply"/>
        <transform name="to_world"><scale value="0.9"/><translate x="-1" y="1.1"/></transform><ref id="checks"/></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.9"/><translate x="1" y="1.1"/></transform><ref id="checks"/></shape>
    <shape type="disk">
        <transform name="to_world"><scale value="0.9"/><translate x="3" y="1.1"/></transform><ref id="checks"/></shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.9"/><translate x="-3" y="-1.1"/></transform><ref id="flat_checks"/></shape>
    <shape type="ply"><string name="filename" value="meshes/uvquad.ply"/>
        <transform name="to_world"><scale value="0.9"/><translate x="-1" y="-1.1"/></transform><ref id="flat_checks"/></shape>
    <shape type="ply"><string name="filename" value="meshes/uvquad.ply"/>
        <transform name="to_world"><scale value="0.9"/><translate x="1" y="-1.1"/></transform>
        <bsdf type="diffuse"><texture type="bitmap" name="reflectance">
            <string name="filename" value="textures/corners.png"/><string name="filter_type" value="nearest"/>
            </texture></bsdf></shape>
    <emitter type="constant"/>
</scene>
