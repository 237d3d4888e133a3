<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="50"/>
        <transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="48"/>
            <rfilter type="gaussian"/></film>
    </sensor>

    <bsdf type="diffuse" id="picture">
        <texture type="bitmap" name="reflectance"><string name="filename" value="textures/corners.png"/>
            <string name="filter_type" value="nearest"/></texture>
    </bsdf>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.9"/><translate x="-1.1" y="0.5"/></transform>
        <ref id="picture"/>
    </shape>
    <shape type="obj"><string name="filename" value="meshes/uvquad.obj"/>
        <transform name="to_world"><scale value="0.9"/><translate x="1.1" y="0.5"/></transform>
        <ref id="picture"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale x="2" y="0.5"/><translate y="-1"/></transform>
        <bsdf type="diffuse"><texture type="checkerboard" name="reflectance">
            <rgb name="color0" value="0.9, 0.1, 0.1"/><rgb name="color1" value="0.1, 0.1, 0.9"/>
            <transform name="to_uv"><scale x="4" y="2"/></transform></texture></bsdf>
    </shape>
    <emitter type="constant"/>
</scene>
