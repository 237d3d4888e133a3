<scene version="3.0.0">
    <integrator type="path"><integer name="max_depth" value="2"/></integrator>
    <sensor type="perspective">
        <float name="fov" value="50"/>
        <transform name="to_world"><lookat origin="0, 0, 4" target="0, 0, 0" up="0, 1, 0"/></transform>
        <sampler type="independent"><integer name="sample_count" value="64"/></sampler>
        <film type="hdrfilm"><integer name="width" value="48"/><integer name="height" value="32"/>
            <rfilter type="box"/></film>
    </sensor>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.55"/><translate x="-1.2" y="0.6"/></transform>
        <bsdf type="diffuse"><texture type="bitmap" name="reflectance"><string name="filename" value="textures/corners.png"/>
            <string name="wrap_mode" value="repeat"/><string name="filter_type" value="nearest"/>
            <transform name="to_uv"><scale x="2.5" y="2"/><translate x="-0.25" y="-0.5"/></transform></texture></bsdf>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.55"/><translate x="0.0" y="0.6"/></transform>
        <bsdf type="diffuse"><texture type="bitmap" name="reflectance"><string name="filename" value="textures/corners.png"/>
            <string name="wrap_mode" value="mirror"/><string name="filter_type" value="nearest"/>
            <transform name="to_uv"><scale x="2.5" y="2"/><translate x="-0.25" y="-0.5"/></transform></texture></bsdf>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.55"/><translate x="1.2" y="0.6"/></transform>
        <bsdf type="diffuse"><texture type="bitmap" name="reflectance"><string name="filename" value="textures/corners.png"/>
            <string name="wrap_mode" value="clamp"/><string name="filter_type" value="nearest"/>
            <transform name="to_uv"><scale x="2.5" y="2"/><translate x="-0.25" y="-0.5"/></transform></texture></bsdf>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.55"/><translate x="-1.2" y="-0.6"/></transform>
        <bsdf type="diffuse"><texture type="bitmap" name="reflectance"><string name="filename" value="textures/corners.png"/>
            <string name="wrap_mode" value="repeat"/><string name="filter_type" value="bilinear"/>
            <transform name="to_uv"><scale x="2.5" y="2"/><translate x="-0.25" y="-0.5"/></transform></texture></bsdf>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.55"/><translate x="0.0" y="-0.6"/></transform>
        <bsdf type="diffuse"><texture type="bitmap" name="reflectance"><string name="filename" value="textures/corners.png"/>
            <string name="wrap_mode" value="mirror"/><string name="filter_type" value="bilinear"/>
            <transform name="to_uv"><scale x="2.5" y="2"/><translate x="-0.25" y="-0.5"/></transform></texture></bsdf>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale value="0.55"/><translate x="1.2" y="-0.6"/></transform>
        <bsdf type="diffuse"><texture type="bitmap" name="reflectance"><string name="filename" value="textures/corners.png"/>
            <string name="wrap_mode" value="clamp"/><string name="filter_type" value="bilinear"/>
            <transform name="to_uv"><scale x="2.5" y="2"/><translate x="-0.25" y="-0.5"/></transform></texture></bsdf>
    </shape>
    <emitter type="constant"/>
</scene>
