<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="8"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="50"/>
        <transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="64"/><integer name="height" value="48"/>
            <rfilter type="box"/></film>
    </sensor>

    <bsdf type="normalmap" id="tilted">
        <texture type="bitmap" name="normalmap"><string name="filename" value="textures/tilts.png"/><boolean name="raw" value="true"/>
            <string name="filter_type" value="nearest"/></texture>
        <bsdf type="diffuse"><rgb name="reflectance" value="0.7"/></bsdf>
    </bsdf>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.9"/><translate x="-1.1"/></transform>
        <ref id="tilted"/>
    </shape>
    <shape type="obj"><string name="filename" value="meshes/uvquad.obj"/>
        <transform name="to_world"><scale value="0.9"/><translate x="1.1"/></transform>
        <ref id="tilted"/>
    </shape>
    <emitter type="point"><point name="position" x="0.5" y="1" z="3"/><rgb name="intensity" value="10"/></emitter>
</scene>
